#include "tessera/server/server.hpp"

#include "tessera/server/database.hpp"
#include "tessera/server/request_handler.hpp"

#include <boost/asio/dispatch.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>

#include <chrono>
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
using namespace std::chrono_literals;

constexpr auto kReadTimeout = 30s;
// Writes get the read timeout plus time for the body at a slow-but-alive 64 KiB/s, so a large
// tile is not cut off while a client that stops reading is eventually dropped.
constexpr std::uint64_t kMinWriteBytesPerSecond = 64 * 1024;

template <class Message>
std::uint64_t body_bytes(const Message& msg) {
    if constexpr (std::is_same_v<typename Message::body_type, http::empty_body>) return 0;
    else return msg.payload_size().value_or(0);
}

class Session : public std::enable_shared_from_this<Session> {
public:
    Session(tcp::socket&& socket, RequestHandler& handler, bool quiet)
        : stream_(std::move(socket)), handler_(handler), quiet_(quiet) {}

    void run() { net::dispatch(stream_.get_executor(), beast::bind_front_handler(&Session::do_read, shared_from_this())); }

private:
    void do_read() {
        parser_.emplace();
        parser_->header_limit(kHeaderLimit);
        parser_->body_limit(kBodyLimit);
        stream_.expires_after(kReadTimeout);
        http::async_read(stream_, buffer_, *parser_, beast::bind_front_handler(&Session::on_read, shared_from_this()));
    }

    void on_read(beast::error_code ec, std::size_t) {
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
                return send(handler_.bad_request_response(http::status::request_header_fields_too_large, "request header too large"));
            if (ec == http::error::body_limit)
                return send(handler_.bad_request_response(http::status::payload_too_large, "request body too large"));
            return send(handler_.bad_request_response(http::status::bad_request, "malformed request: " + ec.message()));
        }
        auto req = parser_->release();
        method_ = std::string(req.method_string());
        target_ = std::string(req.target());
        send(handler_.handle(req));
    }

    void send(Response&& response) {
        auto res = std::make_shared<Response>(std::move(response));
        std::visit(
            [&](auto& msg) {
                status_ = msg.result_int();
                bytes_ = body_bytes(msg);
                stream_.expires_after(kReadTimeout + std::chrono::seconds(bytes_ / kMinWriteBytesPerSecond));
                http::async_write(stream_, msg,
                                  beast::bind_front_handler(&Session::on_write, shared_from_this(), res, msg.need_eof()));
            },
            *res);
    }

    void on_write(std::shared_ptr<Response>, bool close, beast::error_code ec, std::size_t) {
        log(ec);
        if (ec) return;
        if (close) return do_close();
        do_read();
    }

    void log(beast::error_code ec) const {
        if (quiet_) return;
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
    beast::flat_buffer buffer_;
    std::optional<http::request_parser<http::string_body>> parser_;
    RequestHandler& handler_;
    const bool quiet_;
    std::chrono::steady_clock::time_point start_;
    std::string method_, target_;
    unsigned status_ = 0;
    std::uint64_t bytes_ = 0;
};

class Listener : public std::enable_shared_from_this<Listener> {
public:
    Listener(net::io_context& ioc, const tcp::endpoint& endpoint, RequestHandler& handler, bool quiet)
        : ioc_(ioc), acceptor_(net::make_strand(ioc)), handler_(handler), quiet_(quiet) {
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
        if (ec) std::fprintf(stderr, "tessera-serve: accept failed: %s\n", ec.message().c_str());
        else std::make_shared<Session>(std::move(socket), handler_, quiet_)->run();
        do_accept();
    }

    net::io_context& ioc_;
    tcp::acceptor acceptor_;
    RequestHandler& handler_;
    const bool quiet_;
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
    Database db(options.db);
    RequestHandler handler(options, db);
    if (!handler.has_web_root())
        std::fprintf(stderr, "tessera-serve: web viewer folder %s not found; only /api and /tilesets are served\n",
                     options.web.c_str());

    const unsigned threads = options.threads ? options.threads : std::max(1u, std::thread::hardware_concurrency());
    net::io_context ioc{static_cast<int>(threads)};
    auto listener = std::make_shared<Listener>(ioc, resolve_endpoint(ioc, options.host, options.port), handler, options.quiet);

    net::signal_set signals(ioc, SIGINT, SIGTERM);
    signals.async_wait([&](beast::error_code, int) {
        listener->stop();
        ioc.stop();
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
}

}  // namespace tessera::server
