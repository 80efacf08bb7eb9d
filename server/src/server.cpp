#include "tessera/server/server.hpp"

#include "tessera/server/database.hpp"
#include "tessera/server/request_handler.hpp"

#include <boost/asio/dispatch.hpp>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/thread_pool.hpp>
#include <boost/asio/post.hpp>
#include <boost/beast/core.hpp>

#include <sys/socket.h>
#include <sys/uio.h>
#include <sys/socket.h>

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <unordered_map>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <memory>
#include <stdexcept>
#include <thread>
#include <vector>

namespace tessera::server {
namespace {

namespace beast = boost::beast;
namespace net = boost::asio;
using tcp = net::ip::tcp;
// Writes get the request timeout plus time for the body at a slow-but-alive 64 KiB/s, so a large
// tile is not cut off while a client that stops reading is eventually dropped.
constexpr std::uint64_t kMinWriteBytesPerSecond = 64 * 1024;
// API requests block on SQLite and on the group commit; this many may wait at once, so that the
// writes of many concurrent clients share one commit. Tiles never wait for them.
constexpr unsigned kApiWorkers = 32;

template <class Message>
std::uint64_t body_bytes(const Message& msg) {
    if constexpr (std::is_same_v<typename Message::body_type, http::empty_body>) return 0;
    else return msg.payload_size().value_or(0);
}

class Session;

// What every session shares: the handler, the API workers and the list of open sessions, which
// a shutdown walks to close the idle ones.
struct ServerContext {
    RequestHandler& handler;
    net::thread_pool& api_workers;
    bool quiet;
    std::chrono::seconds request_timeout;
    std::atomic<bool> stopping{false};
    std::mutex sessions_mutex;
    std::unordered_map<Session*, std::weak_ptr<Session>> sessions;
};

class Session : public std::enable_shared_from_this<Session> {
public:
    Session(tcp::socket&& socket, ServerContext& ctx) : stream_(std::move(socket)), ctx_(ctx) {
        beast::error_code ec;
        const auto remote = stream_.socket().remote_endpoint(ec);
        address_ = ec ? std::string("?") : remote.address().to_string();
    }
    ~Session() {
        std::lock_guard lock(ctx_.sessions_mutex);
        ctx_.sessions.erase(this);
    }

    void run() {
        beast::error_code ec;
        stream_.socket().native_non_blocking(true, ec);  // send_whole() writes without waiting
        {
            std::lock_guard lock(ctx_.sessions_mutex);
            ctx_.sessions.emplace(this, weak_from_this());
        }
        net::dispatch(stream_.get_executor(), beast::bind_front_handler(&Session::do_read, shared_from_this()));
    }

    // On the session's strand: a connection waiting for a request that has not begun is closed;
    // one reading, handling or answering a request finishes it and closes after the answer.
    void shut_down() {
        net::dispatch(stream_.get_executor(), [self = shared_from_this()] {
            if (self->reading_ && !(self->parser_ && self->parser_->got_some())) {
                // Bytes the reactor has already taken off the socket may still complete this read;
                // such a request is dropped unexecuted (its client sees the close, not an answer).
                self->shut_ = true;
                beast::error_code ec;
                self->stream_.socket().shutdown(tcp::socket::shutdown_both, ec);
                self->stream_.socket().close(ec);
            }
        });
    }

private:
    void do_read() {
        if (ctx_.stopping) return do_close();
        parser_.emplace();
        parser_->header_limit(kHeaderLimit);
        parser_->body_limit(kBodyLimit);
        // One deadline for the whole request: a client trickling its headers (slow loris) is cut
        // when it passes, however steadily it sends.
        stream_.expires_after(ctx_.request_timeout);
        reading_ = true;
        http::async_read(stream_, buffer_, *parser_, beast::bind_front_handler(&Session::on_read, shared_from_this()));
    }

    void on_read(beast::error_code ec, std::size_t) {
        reading_ = false;
        if (shut_) return;
        start_ = std::chrono::steady_clock::now();
        if (ec == http::error::end_of_stream) return do_close();
        if (ec) {
            // A request we cannot parse gets one answer and the connection is closed, since the
            // rest of the byte stream cannot be trusted; I/O errors and timeouts just close.
            if (ec.category() != http::make_error_code(http::error::bad_target).category()) return;
            if (ec == http::error::partial_message) return;
            method_ = "-";
            target_ = "-";
            if (ec == http::error::header_limit)
                return send(ctx_.handler.bad_request_response(http::status::request_header_fields_too_large, "request header too large"));
            if (ec == http::error::body_limit)
                return send(ctx_.handler.bad_request_response(http::status::payload_too_large, "request body too large"));
            return send(ctx_.handler.bad_request_response(http::status::bad_request, "malformed request: " + ec.message()));
        }
        auto req = std::make_shared<Request>(parser_->release());
        method_ = std::string(req->method_string());
        target_ = std::string(req->target());
        if (auto refused = ctx_.handler.rate_limited(*req, address_)) return send(std::move(*refused));
        if (!RequestHandler::is_blocking(*req)) return send(ctx_.handler.handle(*req));
        // The work guard keeps the I/O loop running (also through a shutdown) until the answer is sent.
        net::post(ctx_.api_workers, [self = shared_from_this(), req, guard = net::make_work_guard(stream_.get_executor())] {
            auto res = std::make_shared<Response>(self->ctx_.handler.handle(*req));
            net::dispatch(self->stream_.get_executor(), [self, res] { self->send(std::move(*res)); });
        });
    }

    void send(Response&& response) {
        if (auto* whole = std::get_if<FileReply>(&response)) return send_whole(std::move(*whole));
        auto res = std::make_shared<Response>(std::move(response));
        std::visit(
            [&](auto& msg) {
                if constexpr (!std::is_same_v<std::decay_t<decltype(msg)>, FileReply>) {
                    if (ctx_.stopping) msg.keep_alive(false);
                    status_ = msg.result_int();
                    bytes_ = body_bytes(msg);
                    stream_.expires_after(ctx_.request_timeout + std::chrono::seconds(bytes_ / kMinWriteBytesPerSecond));
                    http::async_write(stream_, msg,
                                      beast::bind_front_handler(&Session::on_write, shared_from_this(), res, msg.need_eof()));
                }
            },
            *res);
    }

    // The prepared header and the entry's bytes in one sendmsg(2), without waiting (the socket is
    // non-blocking); whatever the socket does not take now follows as any other reply.
    void send_whole(FileReply&& reply) {
        const auto& file = *reply.file;
        const bool close = !reply.keep_alive || ctx_.stopping;
        const std::string& head = close ? file.head_close : file.head_keep_alive;
        status_ = 200;
        bytes_ = file.size;
        const std::size_t total = head.size() + file.data->size();
        iovec parts[2] = {{const_cast<char*>(head.data()), head.size()}, {const_cast<char*>(file.data->data()), file.data->size()}};
        msghdr message{};
        message.msg_iov = parts;
        message.msg_iovlen = 2;
        const auto sent = ::sendmsg(stream_.socket().native_handle(), &message, MSG_NOSIGNAL | MSG_DONTWAIT);
        const std::size_t done = sent > 0 ? static_cast<std::size_t>(sent) : 0;
        if (done == total) return on_write({}, close, {}, 0);
        const std::size_t in_head = std::min(done, head.size());
        const std::array<net::const_buffer, 2> rest{net::buffer(head.data() + in_head, head.size() - in_head),
                                                    net::buffer(file.data->data() + (done - in_head), file.data->size() - (done - in_head))};
        stream_.expires_after(ctx_.request_timeout + std::chrono::seconds(bytes_ / kMinWriteBytesPerSecond));
        net::async_write(stream_, rest, [self = shared_from_this(), keep = reply.file, close](beast::error_code ec, std::size_t n) {
            self->on_write({}, close, ec, n);
        });
    }

    void on_write(std::shared_ptr<Response>, bool close, beast::error_code ec, std::size_t) {
        log(ec);
        if (ec) return;
        if (close || ctx_.stopping) return do_close();
        do_read();
    }

    void log(beast::error_code ec) const {
        if (ctx_.quiet) return;
        const auto ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start_).count();
        std::string line = method_ + " " + target_ + " " + std::to_string(status_) + " " + std::to_string(bytes_) + " B ";
        char buf[32];
        std::snprintf(buf, sizeof buf, "%.1f ms", ms);
        line += buf;
        if (ec) line += " (" + ec.message() + ")";
        line += "\n";
        std::fputs(line.c_str(), stderr);  // one call per line keeps lines whole across threads
    }

    void do_close() {
        beast::error_code ec;
        stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
    }

    beast::tcp_stream stream_;
    ServerContext& ctx_;
    std::string address_;
    beast::flat_buffer buffer_;
    std::optional<http::request_parser<http::string_body>> parser_;
    bool reading_ = false;
    bool shut_ = false;  // closed by a shutdown while waiting for a request
    std::chrono::steady_clock::time_point start_;
    std::string method_, target_;
    unsigned status_ = 0;
    std::uint64_t bytes_ = 0;
};

class Listener : public std::enable_shared_from_this<Listener> {
public:
    Listener(net::io_context& ioc, const tcp::endpoint& endpoint, ServerContext& ctx)
        : ioc_(ioc), acceptor_(net::make_strand(ioc)), ctx_(ctx) {
        beast::error_code ec;
        acceptor_.open(endpoint.protocol(), ec);
        if (!ec) acceptor_.set_option(net::socket_base::reuse_address(true), ec);
        if (!ec) acceptor_.bind(endpoint, ec);
        if (!ec) acceptor_.listen(net::socket_base::max_listen_connections, ec);
        if (ec)
            throw std::runtime_error("cannot listen on " + endpoint.address().to_string() + ":" +
                                     std::to_string(endpoint.port()) + ": " + ec.message());
    }

    tcp::endpoint local_endpoint() const { return acceptor_.local_endpoint(); }

    void start() { do_accept(); }

    void stop() {
        net::post(acceptor_.get_executor(), [self = shared_from_this()] {
            beast::error_code ec;
            self->acceptor_.close(ec);
        });
    }

private:
    void do_accept() {
        acceptor_.async_accept(net::make_strand(ioc_), beast::bind_front_handler(&Listener::on_accept, shared_from_this()));
    }

    void on_accept(beast::error_code ec, tcp::socket socket) {
        if (ec == net::error::operation_aborted || !acceptor_.is_open()) return;
        if (ec) {
            std::fprintf(stderr, "tessera-serve: accept failed: %s\n", ec.message().c_str());
        } else {
            socket.set_option(tcp::no_delay(true), ec);
            std::make_shared<Session>(std::move(socket), ctx_)->run();
        }
        do_accept();
    }

    net::io_context& ioc_;
    tcp::acceptor acceptor_;
    ServerContext& ctx_;
};

tcp::endpoint resolve_endpoint(net::io_context& ioc, const std::string& host, std::uint16_t port) {
    beast::error_code ec;
    auto address = net::ip::make_address(host, ec);
    if (!ec) return {address, port};
    tcp::resolver resolver(ioc);
    auto results = resolver.resolve(host, std::to_string(port), ec);
    if (ec || results.empty()) throw std::runtime_error("cannot resolve --host " + host + ": " + ec.message());
    return *results.begin();
}

}  // namespace

void run_server(const ServerOptions& options) {
    const auto store = open_annotation_store(options.db);
    RequestHandler handler(options, *store);
    if (!handler.has_web_root())
        std::fprintf(stderr, "tessera-serve: web viewer folder %s not found; only /api and /tilesets are served\n",
                     options.web.c_str());

    const unsigned threads = options.threads ? options.threads : std::max(1u, std::thread::hardware_concurrency());
    net::io_context ioc{static_cast<int>(threads)};
    net::thread_pool api_workers(kApiWorkers);
    ServerContext ctx{handler, api_workers, options.quiet, std::chrono::seconds(options.request_timeout)};
    auto listener = std::make_shared<Listener>(ioc, resolve_endpoint(ioc, options.host, options.port), ctx);

    // Graceful stop: no new connections, idle ones closed, in-flight requests answered (with
    // Connection: close); run() returns when the last session ends. A watchdog stops the loop
    // if that takes longer than --shutdown-timeout.
    std::mutex stop_mutex;
    std::condition_variable stop_cv;
    bool finished = false;
    std::thread watchdog;
    net::signal_set signals(ioc, SIGINT, SIGTERM);
    signals.async_wait([&](beast::error_code ec, int) {
        if (ec) return;
        ctx.stopping = true;
        listener->stop();
        std::vector<std::shared_ptr<Session>> open;
        {
            std::lock_guard lock(ctx.sessions_mutex);
            for (auto& [_, weak] : ctx.sessions)
                if (auto s = weak.lock()) open.push_back(std::move(s));
        }
        for (auto& s : open) s->shut_down();
        watchdog = std::thread([&, timeout = std::chrono::seconds(options.shutdown_timeout)] {
            std::unique_lock lock(stop_mutex);
            if (!stop_cv.wait_for(lock, timeout, [&] { return finished; })) {
                std::fputs("tessera-serve: in-flight requests did not finish in time; stopping\n", stderr);
                ioc.stop();
            }
        });
    });
    listener->start();

    const auto endpoint = listener->local_endpoint();
    const auto address = endpoint.address();
    const std::string host = address.is_v6() ? "[" + address.to_string() + "]" : address.to_string();
    std::cout << "tessera-serve listening on http://" << host << ":" << endpoint.port() << "/" << std::endl;

    std::vector<std::thread> pool;
    pool.reserve(threads - 1);
    for (unsigned i = 1; i < threads; ++i) pool.emplace_back([&ioc] { ioc.run(); });
    ioc.run();
    for (auto& t : pool) t.join();
    {
        std::lock_guard lock(stop_mutex);
        finished = true;
    }
    stop_cv.notify_all();
    if (watchdog.joinable()) watchdog.join();
    // Requests still on a worker (only after the watchdog fired) finish their writes before the
    // database closes; their answers have no connection left to go to.
    api_workers.join();
}

}  // namespace tessera::server
