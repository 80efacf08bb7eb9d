#include "tessera/server/server.hpp"

#include "tessera/server/database.hpp"
#include "tessera/server/request_handler.hpp"

#include <boost/asio/dispatch.hpp>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/thread_pool.hpp>
#include <boost/beast/core.hpp>

#include <sys/resource.h>
#include <sys/sendfile.h>
#include <sys/socket.h>
#include <sys/uio.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <unordered_map>
#include <cerrno>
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
// Each I/O thread runs its own io_context, so a connection's handlers never pass between threads
// and need no strand; the concrete executor type spares the type-erased one's indirection.
using Executor = net::io_context::executor_type;
using Stream = beast::basic_stream<tcp, Executor, beast::unlimited_rate_policy>;
using Socket = Stream::socket_type;
using Acceptor = net::basic_socket_acceptor<tcp, Executor>;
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
    unsigned max_connections;
    std::atomic<std::int64_t> body_bytes_free;  // of --max-body-memory, for bodies being received
    std::atomic<unsigned> connections{0};
    std::atomic<bool> stopping{false};
    std::mutex sessions_mutex;
    std::unordered_map<Session*, std::weak_ptr<Session>> sessions;
};

class Session : public std::enable_shared_from_this<Session> {
public:
    Session(Socket&& socket, ServerContext& ctx) : stream_(std::move(socket)), write_timer_(stream_.get_executor()), ctx_(ctx) {
        beast::error_code ec;
        const auto remote = stream_.socket().remote_endpoint(ec);
        address_ = ec ? std::string("?") : remote.address().to_string();
        ++ctx_.connections;
    }
    ~Session() {
        release_body_bytes();
        --ctx_.connections;
        std::lock_guard lock(ctx_.sessions_mutex);
        ctx_.sessions.erase(this);
    }

    void run() {
        beast::error_code ec;
        stream_.socket().native_non_blocking(true, ec);  // write_file() sends without waiting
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
        release_body_bytes();
        parser_.emplace();
        parser_->header_limit(kHeaderLimit);
        parser_->body_limit(kBodyLimit);
        // One deadline for the whole request: a client trickling its headers (slow loris) is cut
        // when it passes, however steadily it sends.
        stream_.expires_after(ctx_.request_timeout);
        reading_ = true;
        http::async_read_header(stream_, buffer_, *parser_, beast::bind_front_handler(&Session::on_header, shared_from_this()));
    }

    // Between header and body: the framing is checked, and the body's bytes are taken from the
    // shared budget before they are read, so that many slow uploads cannot fill the memory.
    void on_header(beast::error_code ec, std::size_t) {
        if (ec || shut_) return on_read(ec, 0);
        const auto& h = parser_->get();
        // A body framed by anything but chunked or Content-Length cannot be delimited: reading
        // on would take its bytes for the next request (RFC 9112 6.3).
        if (h.count(http::field::transfer_encoding) && (!parser_->chunked() || h.count(http::field::content_length)))
            return refuse(http::status::bad_request, "Transfer-Encoding other than chunked (or with Content-Length) is not supported");
        const std::uint64_t body = parser_->chunked() ? kBodyLimit : parser_->content_length().value_or(0);
        if (body > 0) {
            if (ctx_.body_bytes_free.fetch_sub(static_cast<std::int64_t>(body)) < static_cast<std::int64_t>(body)) {
                ctx_.body_bytes_free += static_cast<std::int64_t>(body);
                return refuse(http::status::service_unavailable, "too many request bodies are being received (--max-body-memory); retry shortly");
            }
            body_reserved_ = body;
        }
        if (parser_->is_done()) return on_read({}, 0);
        http::async_read(stream_, buffer_, *parser_, beast::bind_front_handler(&Session::on_read, shared_from_this()));
    }

    void release_body_bytes() {
        ctx_.body_bytes_free += static_cast<std::int64_t>(body_reserved_);
        body_reserved_ = 0;
    }

    // An answer to a request that is not read on; the connection closes after it.
    void refuse(http::status status, const std::string& message) {
        reading_ = false;
        method_ = std::string(parser_->get().method_string());
        target_ = std::string(parser_->get().target());
        start_ = std::chrono::steady_clock::now();
        auto res = ctx_.handler.bad_request_response(status, message);
        if (status == http::status::service_unavailable) res.set(http::field::retry_after, "1");
        send(std::move(res));
    }

    // The last resort: an exception out of the handler is a 500 and a log line, never the end of
    // the process.
    Response answer(const Request& req) {
        try {
            if (auto refused = ctx_.handler.rate_limited(req, address_)) return std::move(*refused);
            return ctx_.handler.handle(req);
        } catch (const std::exception& e) {
            std::fprintf(stderr, "tessera-serve: %s %s: uncaught: %s\n", method_.c_str(), target_.c_str(), e.what());
        } catch (...) {
            std::fprintf(stderr, "tessera-serve: %s %s: uncaught exception\n", method_.c_str(), target_.c_str());
        }
        return ctx_.handler.bad_request_response(http::status::internal_server_error, "internal error (see the server log)");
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
        if (!RequestHandler::is_blocking(*req)) return send(answer(*req));
        // The work guard keeps the I/O loop running (also through a shutdown) until the answer is sent.
        net::post(ctx_.api_workers, [self = shared_from_this(), req, guard = net::make_work_guard(stream_.get_executor())] {
            auto res = std::make_shared<Response>(self->answer(*req));
            net::dispatch(self->stream_.get_executor(), [self, res] { self->send(std::move(*res)); });
        });
    }

    void send(Response&& response) {
        if (auto* file = std::get_if<FileReply>(&response)) return send_file(std::move(*file));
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

    void send_file(FileReply&& reply) {
        out_.close = !reply.keep_alive || ctx_.stopping;
        if (reply.header) {
            if (ctx_.stopping) reply.header->keep_alive(false);
            status_ = reply.header->result_int();
            out_.own_head = header_bytes(reply.header->base());
            out_.head = &out_.own_head;
        } else {
            status_ = 200;
            out_.head = out_.close ? &reply.file->head_close : &reply.file->head_keep_alive;
        }
        out_.file = std::move(reply.file);
        out_.head_sent = 0;
        out_.next = reply.offset;
        out_.end = reply.offset + reply.length;
        out_.waited = false;
        bytes_ = reply.length;
        write_file();
    }

    // Sends what is left of the file reply without waiting: header and bytes from memory in one
    // sendmsg(2), or the header (MSG_MORE) then sendfile(2) from the entry's open file. When the
    // socket takes no more, waits until it does, within the same deadline as any other reply.
    void write_file() {
        const int socket = stream_.socket().native_handle();
        const CachedFile& file = *out_.file;
        for (;;) {
            const std::string& head = *out_.head;
            const std::size_t head_left = head.size() - out_.head_sent;
            const std::uint64_t body_left = out_.end - out_.next;
            if (head_left == 0 && body_left == 0) return finish_file({});
            ssize_t sent;
            if (file.data) {
                iovec parts[2] = {{const_cast<char*>(head.data()) + out_.head_sent, head_left},
                                  {const_cast<char*>(file.data->data()) + out_.next, static_cast<std::size_t>(body_left)}};
                msghdr message{};
                message.msg_iov = head_left ? parts : parts + 1;
                message.msg_iovlen = head_left ? 2 : 1;
                sent = ::sendmsg(socket, &message, MSG_NOSIGNAL | MSG_DONTWAIT);
            } else if (head_left) {
                sent = ::send(socket, head.data() + out_.head_sent, head_left, MSG_NOSIGNAL | MSG_DONTWAIT | (body_left ? MSG_MORE : 0));
            } else {
                auto offset = static_cast<off_t>(out_.next);
                sent = ::sendfile(socket, file.fd, &offset, static_cast<std::size_t>(std::min<std::uint64_t>(body_left, 1 << 30)));
                if (sent == 0) return finish_file(beast::errc::make_error_code(beast::errc::io_error));  // the file shrank
            }
            if (sent < 0) {
                if (errno == EINTR) continue;
                if (errno == EAGAIN || errno == EWOULDBLOCK) return wait_writable();
                return finish_file(beast::error_code(errno, boost::system::system_category()));
            }
            auto n = static_cast<std::size_t>(sent);
            const auto in_head = std::min(n, head_left);
            out_.head_sent += in_head;
            out_.next += n - in_head;
        }
    }

    void wait_writable() {
        if (!out_.waited) {
            out_.waited = true;
            write_timer_.expires_after(ctx_.request_timeout + std::chrono::seconds(bytes_ / kMinWriteBytesPerSecond));
            write_timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
                // A handler queued just before the reply finished finds the timer reset to never.
                if (ec || self->write_timer_.expiry() > std::chrono::steady_clock::now()) return;
                self->timed_out_ = true;
                beast::error_code ignored;
                self->stream_.socket().close(ignored);
            });
        }
        stream_.socket().async_wait(Socket::wait_write, [self = shared_from_this()](beast::error_code ec) {
            if (self->timed_out_) return self->finish_file(beast::error::timeout);
            if (ec) return self->finish_file(ec);
            self->write_file();
        });
    }

    void finish_file(beast::error_code ec) {
        if (out_.waited) write_timer_.expires_at(std::chrono::steady_clock::time_point::max());
        out_.file.reset();
        on_write(nullptr, out_.close, ec, 0);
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

    Stream stream_;
    net::basic_waitable_timer<std::chrono::steady_clock, net::wait_traits<std::chrono::steady_clock>, Executor> write_timer_;
    ServerContext& ctx_;
    std::string address_;
    beast::flat_buffer buffer_;
    std::optional<http::request_parser<http::string_body>> parser_;
    std::uint64_t body_reserved_ = 0;  // bytes of ctx_.body_bytes_free this request's body holds
    bool reading_ = false;
    bool shut_ = false;      // closed by a shutdown while waiting for a request
    bool timed_out_ = false;  // a file reply passed its write deadline
    // The file reply being sent: its header (the entry's prepared one or own_head) and the bytes
    // [next, end) still to go.
    struct {
        std::shared_ptr<const CachedFile> file;
        const std::string* head = nullptr;
        std::string own_head;
        std::size_t head_sent = 0;
        std::uint64_t next = 0, end = 0;
        bool close = false, waited = false;
    } out_;
    std::chrono::steady_clock::time_point start_;
    std::string method_, target_;
    unsigned status_ = 0;
    std::uint64_t bytes_ = 0;
};

// Accepts on the first I/O thread's io_context and hands the connections to the io_contexts in
// turn.
class Listener : public std::enable_shared_from_this<Listener> {
public:
    Listener(std::vector<std::unique_ptr<net::io_context>>& contexts, const tcp::endpoint& endpoint, ServerContext& ctx)
        : contexts_(contexts), acceptor_(contexts.front()->get_executor()), ctx_(ctx) {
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
        auto& context = *contexts_[next_++ % contexts_.size()];
        acceptor_.async_accept(context, beast::bind_front_handler(&Listener::on_accept, shared_from_this()));
    }

    void on_accept(beast::error_code ec, Socket socket) {
        if (ec == net::error::operation_aborted || !acceptor_.is_open() || ctx_.stopping) return;
        if (ec) {
            std::fprintf(stderr, "tessera-serve: accept failed: %s\n", ec.message().c_str());
        } else if (ctx_.connections >= ctx_.max_connections) {
            // Refused before any of its bytes are read: a few bytes out, no state kept.
            static constexpr char kBusy[] =
                "HTTP/1.1 503 Service Unavailable\r\nContent-Type: text/plain; charset=utf-8\r\nRetry-After: 1\r\n"
                "Connection: close\r\nContent-Length: 46\r\n\r\ntoo many open connections (--max-connections)\n";
            ::send(socket.native_handle(), kBusy, sizeof kBusy - 1, MSG_DONTWAIT | MSG_NOSIGNAL);
            socket.shutdown(tcp::socket::shutdown_both, ec);
            socket.close(ec);
        } else {
            socket.set_option(tcp::no_delay(true), ec);
            std::make_shared<Session>(std::move(socket), ctx_)->run();
        }
        do_accept();
    }

    std::vector<std::unique_ptr<net::io_context>>& contexts_;
    Acceptor acceptor_;
    ServerContext& ctx_;
    std::size_t next_ = 0;
};

// Every cached file holds a descriptor: the soft limit is raised to the hard one.
void raise_open_file_limit() {
    rlimit limit{};
    if (::getrlimit(RLIMIT_NOFILE, &limit) != 0 || limit.rlim_cur >= limit.rlim_max) return;
    limit.rlim_cur = limit.rlim_max;
    ::setrlimit(RLIMIT_NOFILE, &limit);
}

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
    // A client that closes while sendfile(2) writes to it must give EPIPE, not kill the server.
    std::signal(SIGPIPE, SIG_IGN);
    raise_open_file_limit();
    const auto store = options.db.empty() ? nullptr : open_annotation_store(options.db);
    RequestHandler handler(options, store.get());
    // A folder asked for must be there; serving tiles without a viewer is legitimate, so a default
    // that finds none only says where it looked.
    if (!handler.has_web_root() && !options.web.empty())
        throw std::runtime_error("--web " + options.web.string() + ": no such folder (the built web viewer, web/dist after npm run build)");
    if (!handler.has_web_root()) {
        std::string looked;
        for (const auto& p : default_web_roots()) looked += (looked.empty() ? "" : ", ") + p.string();
        std::fprintf(stderr, "tessera-serve: no web viewer found (looked in %s; pass --web DIR); only /api and /tilesets are served\n",
                     looked.c_str());
    }
    if (!store) std::fprintf(stderr, "tessera-serve: no --db: the annotation API answers 503 (no annotation store)\n");

    const unsigned threads = options.threads ? options.threads : std::max(1u, std::thread::hardware_concurrency());
    net::thread_pool api_workers(kApiWorkers);
    ServerContext ctx{handler, api_workers, options.quiet, std::chrono::seconds(options.request_timeout), options.max_connections,
                      static_cast<std::int64_t>(options.max_body_memory) * 1024 * 1024};
    // Declared after ctx: sessions still queued when a loop is destroyed (after the watchdog) use it.
    std::vector<std::unique_ptr<net::io_context>> contexts;
    std::vector<net::executor_work_guard<Executor>> open_until_stopped;  // a loop with no connection yet keeps running
    for (unsigned i = 0; i < threads; ++i) {
        contexts.push_back(std::make_unique<net::io_context>(1));
        open_until_stopped.push_back(net::make_work_guard(contexts.back()->get_executor()));
    }
    net::io_context& first = *contexts.front();
    auto listener = std::make_shared<Listener>(contexts, resolve_endpoint(first, options.host, options.port), ctx);

    // Graceful stop: no new connections, idle ones closed, in-flight requests answered (with
    // Connection: close); the loops return when their last session ends. A watchdog stops them
    // if that takes longer than --shutdown-timeout.
    std::mutex stop_mutex;
    std::condition_variable stop_cv;
    bool finished = false;
    std::thread watchdog;
    net::signal_set signals(first, SIGINT, SIGTERM);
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
        for (auto& guard : open_until_stopped) guard.reset();
        watchdog = std::thread([&, timeout = std::chrono::seconds(options.shutdown_timeout)] {
            std::unique_lock lock(stop_mutex);
            if (!stop_cv.wait_for(lock, timeout, [&] { return finished; })) {
                std::fputs("tessera-serve: in-flight requests did not finish in time; stopping\n", stderr);
                for (auto& context : contexts) context->stop();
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
    for (unsigned i = 1; i < threads; ++i) pool.emplace_back([&context = *contexts[i]] { context.run(); });
    first.run();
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
