#pragma once
// Helpers of the server tests: tessera-serve started as a real process on --port 0, and a
// synchronous Beast client that speaks HTTP/1.1 to it over loopback.
#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <gtest/gtest.h>

#ifdef TESSERA_WITH_POSTGRESQL
#include <libpq-fe.h>
#endif
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cctype>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace tessera::test {
namespace fs = std::filesystem;
namespace beast = boost::beast;
namespace http = beast::http;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Reply = http::response<http::string_body>;

// The annotation tests run against SQLite, or against PostgreSQL when TESSERA_TEST_POSTGRESQL
// names a server (a URI ending in '/' to which a database name is appended, whose user may create
// databases) or TESSERA_TEST_POSTGRESQL_FILE a file holding one (what tests/server/pg_test_server.sh
// writes; ctest runs it for the *_pg tests). "" means SQLite.
inline std::string postgresql_server() {
    if (const char* uri = std::getenv("TESSERA_TEST_POSTGRESQL"); uri && *uri) return uri;
    const char* file = std::getenv("TESSERA_TEST_POSTGRESQL_FILE");
    if (!file || !*file) return {};
    std::ifstream in(file);
    std::string uri;
    if (!(in >> uri))
        throw std::runtime_error(std::string("TESSERA_TEST_POSTGRESQL_FILE=") + file +
                                 " cannot be read: the PostgreSQL test server is not running (see the output of the "
                                 "pg.server.start test, tests/server/pg_test_server.sh)");
    return uri;
}
inline bool testing_postgresql() { return !postgresql_server().empty(); }

#ifdef TESSERA_WITH_POSTGRESQL
// Runs SQL on a PostgreSQL database; throws with the server's message.
inline void pg_exec(const std::string& uri, const std::string& sql) {
    std::unique_ptr<PGconn, void (*)(PGconn*)> conn(PQconnectdb(uri.c_str()), PQfinish);
    if (PQstatus(conn.get()) != CONNECTION_OK) throw std::runtime_error(std::string("test database: ") + PQerrorMessage(conn.get()));
    std::unique_ptr<PGresult, void (*)(PGresult*)> res(PQexec(conn.get(), sql.c_str()), PQclear);
    const auto status = PQresultStatus(res.get());
    if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK)
        throw std::runtime_error("test database: " + sql + ": " + PQresultErrorMessage(res.get()));
}

// The databases this test process made, dropped after its last test (a gtest environment: at
// exit, libpq's TLS library may already be torn down).
class TestDatabases : public ::testing::Environment {
public:
    // True the first time `name` is added.
    bool add(const std::string& server, const std::string& name) {
        std::lock_guard lock(mutex_);
        server_ = server;
        return names_.insert(name).second;
    }
    void TearDown() override {
        for (const auto& name : names_) {
            try {
                pg_exec(server_ + "postgres", "DROP DATABASE IF EXISTS " + name + " WITH (FORCE)");
            } catch (const std::exception&) {
                // the test server is gone already, and the database with it
            }
        }
    }

private:
    std::mutex mutex_;
    std::string server_;
    std::set<std::string> names_;
};
inline TestDatabases* const test_databases = static_cast<TestDatabases*>(::testing::AddGlobalTestEnvironment(new TestDatabases));
#endif

// The --db value of a test's store `name`: the SQLite file dir/name, or (testing PostgreSQL) a
// database of this test process made empty the first time the name is asked for, so a test that
// reopens its store gets the same one.
inline std::string test_database(const fs::path& dir, const std::string& name) {
    const auto server = postgresql_server();
    if (server.empty()) return (dir / name).string();
#ifdef TESSERA_WITH_POSTGRESQL
    std::string db = "t" + std::to_string(getpid()) + "_";
    for (char c : name) db += std::isalnum(static_cast<unsigned char>(c)) ? static_cast<char>(std::tolower(static_cast<unsigned char>(c))) : '_';
    db = db.substr(0, 63);
    if (test_databases->add(server, db)) {
        pg_exec(server + "postgres", "DROP DATABASE IF EXISTS " + db + " WITH (FORCE)");
        pg_exec(server + "postgres", "CREATE DATABASE " + db);
    }
    return server + db;
#else
    throw std::runtime_error("these tests were built without libpq, so they cannot run against PostgreSQL");
#endif
}

// A running tessera-serve; stopped with SIGTERM when destroyed.
class ServerProcess {
public:
    explicit ServerProcess(const std::vector<std::string>& args) {
        int fds[2];
        if (pipe(fds) != 0) return;
        pid_ = fork();
        if (pid_ == 0) {
            dup2(fds[1], STDOUT_FILENO);
            close(fds[0]);
            close(fds[1]);
            std::vector<char*> argv;
            std::string exe = TESSERA_SERVE_EXE;
            argv.push_back(exe.data());
            std::vector<std::string> copy = args;
            for (auto& a : copy) argv.push_back(a.data());
            argv.push_back(nullptr);
            execv(exe.c_str(), argv.data());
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
