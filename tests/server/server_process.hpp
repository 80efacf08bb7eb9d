#pragma once
// Helpers of the server tests: tessera-serve started as a real process on --port 0, and a
// synchronous Beast client that speaks HTTP/1.1 to it over loopback.
#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>

#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace tessera::test {
namespace fs = std::filesystem;
namespace beast = boost::beast;
namespace http = beast::http;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Reply = http::response<http::string_body>;

// A running tessera-serve; stopped with SIGTERM when destroyed.
class ServerProcess {
public:
    // `launcher`: a command the server runs under (its words before the server's path), such as
    // unshare(1) to give it a mount of its own. `exe`: another copy of the server to run (one
    // placed in an install layout); `cwd`: the folder it starts in.
    explicit ServerProcess(const std::vector<std::string>& args, const std::vector<std::string>& launcher = {},
                           const std::string& exe_path = {}, const std::string& cwd = {}) {
        int fds[2];
        if (pipe(fds) != 0) return;
        pid_ = fork();
        if (pid_ == 0) {
            dup2(fds[1], STDOUT_FILENO);
            close(fds[0]);
            close(fds[1]);
            std::vector<char*> argv;
            std::vector<std::string> words = launcher;
            for (auto& w : words) argv.push_back(w.data());
            // TESSERA_TEST_SERVE_EXE runs the tests against another build (an older one, to see
            // that a regression test fails there).
            const char* other = std::getenv("TESSERA_TEST_SERVE_EXE");
            std::string exe = !exe_path.empty() ? exe_path : other && *other ? other : TESSERA_SERVE_EXE;
            if (!cwd.empty() && chdir(cwd.c_str()) != 0) _exit(126);
            argv.push_back(exe.data());
            std::vector<std::string> copy = args;
            for (auto& a : copy) argv.push_back(a.data());
            argv.push_back(nullptr);
            if (words.empty()) execv(exe.c_str(), argv.data());
            else execvp(argv[0], argv.data());
            _exit(127);
        }
        close(fds[1]);
        out_ = fds[0];
        std::string line;
        while (line.find('\n') == std::string::npos) {
            pollfd p{out_, POLLIN, 0};
            if (poll(&p, 1, 10000) <= 0) break;
            char buf[256];
            const auto n = read(out_, buf, sizeof buf);
            if (n <= 0) break;
            line.append(buf, static_cast<std::size_t>(n));
        }
        line_ = line.substr(0, line.find('\n'));
        const std::string prefix = "tessera-serve listening on http://127.0.0.1:";
        if (line_.starts_with(prefix) && line_.ends_with("/"))
            port_ = static_cast<unsigned short>(std::stoi(line_.substr(prefix.size())));
    }
    ~ServerProcess() { stop(); }

    unsigned short port() const { return port_; }
    const std::string& line() const { return line_; }
    pid_t pid() const { return pid_; }

    // SIGKILL: no chance to finish anything (durability tests).
    void kill_hard() {
        if (pid_ <= 0) return;
        kill(pid_, SIGKILL);
        int status = 0;
        waitpid(pid_, &status, 0);
        pid_ = -1;
        close(out_);
    }

    // SIGTERM, then the exit status (-1 if it did not exit normally).
    int stop() {
        if (pid_ <= 0) return exit_status_;
        kill(pid_, SIGTERM);
        int status = 0;
        waitpid(pid_, &status, 0);
        pid_ = -1;
        close(out_);
        exit_status_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
        return exit_status_;
    }

private:
    pid_t pid_ = -1;
    int out_ = -1;
    unsigned short port_ = 0;
    std::string line_;
    int exit_status_ = -1;
};

class Connection {
public:
    explicit Connection(unsigned short port) : socket_(ioc_) { socket_.connect({net::ip::make_address("127.0.0.1"), port}); }

    Reply send(http::verb method, const std::string& target, const std::vector<std::pair<std::string, std::string>>& headers = {},
               const std::optional<std::string>& body = std::nullopt) {
        http::request<http::string_body> req{method, target, 11};
        req.set(http::field::host, "127.0.0.1");
        for (const auto& [k, v] : headers) req.set(k, v);
        if (body) {
            req.body() = *body;
            req.prepare_payload();
        }
        http::write(socket_, req);
        http::response_parser<http::string_body> parser;
        parser.body_limit(64 * 1024 * 1024);
        if (method == http::verb::head) parser.skip(true);
        http::read(socket_, buffer_, parser);
        return parser.release();
    }

    void write_only(const std::string& bytes) { net::write(socket_, net::buffer(bytes)); }

    // Some bytes of what the server sends (blocking until there are some).
    std::size_t read_some(std::size_t n) {
        std::string buf(n, '\0');
        return socket_.read_some(net::buffer(buf));
    }

    // Closes with a reset (SO_LINGER 0), as a client that goes away mid-reply does.
    void reset() {
        socket_.set_option(net::socket_base::linger(true, 0));
        socket_.close();
    }

    // Raw bytes out; everything the server answers until it closes the connection.
    // The server may answer and close before all bytes are sent (413): a failed write still reads.
    std::string raw(const std::string& bytes) {
        beast::error_code ec;
        net::write(socket_, net::buffer(bytes), ec);
        std::string out;
        char buf[4096];
        for (;;) {
            const auto n = socket_.read_some(net::buffer(buf), ec);
            out.append(buf, n);
            if (ec) break;
        }
        return out;
    }

private:
    net::io_context ioc_;
    tcp::socket socket_;
    beast::flat_buffer buffer_;
};

inline Reply get(unsigned short port, const std::string& target, const std::vector<std::pair<std::string, std::string>>& headers = {}) {
    return Connection(port).send(http::verb::get, target, headers);
}

inline std::string header(const Reply& r, http::field f) { return std::string(r[f]); }

inline void write_file(const fs::path& p, const std::string& data) {
    fs::create_directories(p.parent_path());
    std::ofstream(p, std::ios::binary) << data;
}

}  // namespace tessera::test
