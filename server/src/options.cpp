#include "tessera/server/options.hpp"
#include "tessera/server/sha256.hpp"
#include "tessera/server/static_files.hpp"

#include <boost/program_options.hpp>
#include <nlohmann/json.hpp>

#include <cctype>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace po = boost::program_options;

namespace tessera::server {
namespace {

po::options_description make_description() {
    po::options_description desc(
        "Usage: tessera-serve [options] --tilesets DIR --port N [--db FILE|URI]\n\nOptions");
    desc.add_options()
        ("help", "print this help and exit")
        ("config", po::value<std::string>(), "JSON config file (keys = long option names); flags override it")
        ("tilesets", po::value<std::string>(), "folder whose sub-folders hold tileset.json (required)")
        ("db", po::value<std::string>(), "annotation store: SQLite database file, created if missing, or a postgresql://user@host/dbname URI (default: none, tiles and the viewer only)")
        ("port", po::value<unsigned>(), "TCP port, 0 = any free port (required)")
        ("host", po::value<std::string>(), "address to listen on (default 127.0.0.1)")
        ("web", po::value<std::string>(), "built web viewer folder (default: the viewer installed or built with this executable)")
        ("threads", po::value<unsigned>(), "I/O threads (default: hardware concurrency)")
        ("cors-origin", po::value<std::string>(), "send CORS headers for this origin, or * (default: none)")
        ("max-age", po::value<unsigned>(), "Cache-Control max-age in seconds for tiles and static assets (default 3600)")
        ("quiet", "do not log one line per request on stderr")
        ("vocabulary", po::value<std::vector<std::string>>(), "extra vocabulary JSON extending the built-in one (repeatable)")
        ("tokens", po::value<std::string>(), "JSON file of API tokens: [{\"sha256\" (or \"token\"), \"user\", \"role\": viewer|surveyor|reviewer|admin}]")
        ("public-read", po::value<bool>(), "read the annotation API without a token: true (default) or false")
        ("zones", po::value<std::string>(), "JSON file of named zones per tileset (default: each tileset's top-level tiles)")
        ("rate-read", po::value<double>(), "API reads per second per token (or client address), bursts of as many; 0 = no limit (default)")
        ("rate-write", po::value<double>(), "API writes per second per token (or client address), bursts of as many; 0 = no limit (default)")
        ("request-timeout", po::value<unsigned>(), "seconds to receive one whole request, idle keep-alive time included (default 30)")
        ("shutdown-timeout", po::value<unsigned>(), "seconds in-flight requests get to finish on SIGTERM/SIGINT (default 10)")
        ("public-url", po::value<std::string>(), "http(s)://host[:port][/prefix] that annotation ids and links start with (default: from the Host header)")
        ("max-connections", po::value<unsigned>(), "open connections at once; more are answered 503 and closed (default 1024)")
        ("max-body-memory", po::value<unsigned>(), "MiB of request bodies received at once; a request beyond is answered 503 (default 64)")
        ("work-timeout", po::value<unsigned>(), "seconds one API request may work before it is answered 503 (default 10)");
    return desc;
}

// Scheme and authority (and a path prefix) without a trailing slash, checked like a Host header.
std::string checked_public_url(std::string url, const std::string& where) {
    while (!url.empty() && url.back() == '/') url.pop_back();
    const auto scheme = url.find("://");
    const auto authority_end = scheme == std::string::npos ? scheme : url.find('/', scheme + 3);
    const auto prefix = authority_end == std::string::npos ? std::string() : url.substr(authority_end);
    const bool ok = (url.starts_with("http://") || url.starts_with("https://")) &&
                    valid_host(std::string_view(url).substr(scheme + 3, authority_end == std::string::npos ? std::string::npos : authority_end - scheme - 3)) &&
                    prefix.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-._~/") == std::string::npos;
    if (!ok) throw std::runtime_error(where + ": expected http://host[:port] or https://host[:port], optionally with a /path prefix");
    return url;
}

std::uint16_t checked_port(long long value, const std::string& where) {
    if (value < 0 || value > 65535) throw std::runtime_error(where + ": port must be 0..65535");
    return static_cast<std::uint16_t>(value);
}

std::vector<ApiToken> parse_tokens(const nlohmann::json& j, const std::string& where) {
    const auto& list = j.is_object() && j.contains("tokens") ? j["tokens"] : j;
    if (!list.is_array()) throw std::runtime_error(where + ": expected an array of {token, user, role}");
    std::vector<ApiToken> out;
    for (std::size_t i = 0; i < list.size(); ++i) {
        const auto& t = list[i];
        const std::string at = where + ", token " + std::to_string(i + 1);
        auto text = [&](const char* key) {
            if (!t.is_object() || !t.contains(key) || !t[key].is_string() || t[key].get<std::string>().empty())
                throw std::runtime_error(at + ": \"" + key + "\" must be a non-empty string");
            return t[key].get<std::string>();
        };
        std::string digest;
        if (t.is_object() && t.contains("sha256")) {
            digest = text("sha256");
            for (auto& c : digest) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
            if (digest.size() != 64 || digest.find_first_not_of("0123456789abcdef") != std::string::npos)
                throw std::runtime_error(at + ": \"sha256\" must be 64 hex digits");
        } else {
            digest = sha256_hex(text("token"));
        }
        const auto role_text = text("role");
        const auto role = role_from_name(role_text);
        if (!role || *role == Role::none) {
            const std::string renamed = role_text == "reader"   ? " (reader is now viewer)"
                                        : role_text == "editor" ? " (editor is now surveyor, or reviewer to edit anyone's)"
                                                                : "";
            throw std::runtime_error(at + ": role must be viewer, surveyor, reviewer or admin, not \"" + role_text + "\"" + renamed);
        }
        out.push_back(ApiToken{digest, text("user"), *role});
    }
    return out;
}

// A JSON file, or an error naming what it is (`what`: "tokens file", "config file") and the file.
nlohmann::json read_json_file(const std::filesystem::path& file, const std::string& what) {
    std::ifstream in(file);
    if (!in) throw std::runtime_error("cannot read " + what + " " + file.string());
    nlohmann::json j;
    try {
        in >> j;
    } catch (const nlohmann::json::parse_error& e) {
        throw std::runtime_error(what + " " + file.string() + " is not valid JSON: " + e.what());
    }
    return j;
}

std::vector<ApiToken> read_tokens_file(const std::filesystem::path& file) {
    return parse_tokens(read_json_file(file, "tokens file"), "tokens file " + file.string());
}

// Config values are applied first; each must have the type its flag takes.
void apply_config(const std::filesystem::path& file, ServerOptions& o, bool& have_tilesets,
                  bool& have_db, bool& have_port) {
    const nlohmann::json j = read_json_file(file, "config file");
    if (!j.is_object()) throw std::runtime_error("config file " + file.string() + ": expected a JSON object");
    for (const auto& [key, value] : j.items()) {
        const std::string where = "config file " + file.string() + ", key \"" + key + "\"";
        auto need = [&](bool ok, const char* what) {
            if (!ok) throw std::runtime_error(where + ": expected " + what);
        };
        if (key == "tilesets") { need(value.is_string(), "a string"); o.tilesets = value.get<std::string>(); have_tilesets = true; }
        else if (key == "db") { need(value.is_string(), "a string"); o.db = value.get<std::string>(); have_db = true; }
        else if (key == "port") { need(value.is_number_integer(), "an integer"); o.port = checked_port(value.get<long long>(), where); have_port = true; }
        else if (key == "host") { need(value.is_string(), "a string"); o.host = value.get<std::string>(); }
        else if (key == "web") { need(value.is_string(), "a string"); o.web = value.get<std::string>(); }
        else if (key == "threads") { need(value.is_number_unsigned(), "a non-negative integer"); o.threads = value.get<unsigned>(); }
        else if (key == "cors-origin") { need(value.is_string(), "a string"); o.cors_origin = value.get<std::string>(); }
        else if (key == "max-age") { need(value.is_number_unsigned(), "a non-negative integer"); o.max_age = value.get<unsigned>(); }
        else if (key == "rate-read" || key == "rate-write") {
            need(value.is_number() && value.get<double>() >= 0, "a non-negative number");
            (key == "rate-read" ? o.rate_read : o.rate_write) = value.get<double>();
        }
        else if (key == "request-timeout" || key == "shutdown-timeout") {
            need(value.is_number_unsigned() && value.get<unsigned>() > 0, "a positive integer");
            (key == "request-timeout" ? o.request_timeout : o.shutdown_timeout) = value.get<unsigned>();
        }
        else if (key == "quiet") { need(value.is_boolean(), "true or false"); o.quiet = value.get<bool>(); }
        else if (key == "vocabulary") {
            need(value.is_string() || value.is_array(), "a file name or an array of file names");
            for (const auto& v : value.is_array() ? value : nlohmann::json::array({value})) {
                need(v.is_string(), "a file name or an array of file names");
                o.vocabulary.emplace_back(v.get<std::string>());
            }
        }
        else if (key == "public-url") { need(value.is_string(), "a string"); o.public_url = checked_public_url(value.get<std::string>(), where); }
        else if (key == "max-connections" || key == "max-body-memory" || key == "work-timeout") {
            need(value.is_number_unsigned() && value.get<unsigned>() > 0, "a positive integer");
            (key == "max-connections" ? o.max_connections : key == "max-body-memory" ? o.max_body_memory : o.work_timeout) = value.get<unsigned>();
        }
        else if (key == "public-read") { need(value.is_boolean(), "true or false"); o.public_read = value.get<bool>(); }
        else if (key == "zones") { need(value.is_string(), "a file name"); o.zones = value.get<std::string>(); }
        else if (key == "tokens") {
            need(value.is_string() || value.is_array(), "a tokens file name or an array of {token, user, role}");
            auto tokens = value.is_string() ? read_tokens_file(value.get<std::string>()) : parse_tokens(value, where);
            o.tokens.insert(o.tokens.end(), tokens.begin(), tokens.end());
        }
        else throw std::runtime_error(where + ": unknown key");
    }
}

}  // namespace

const char* role_name(Role role) {
    switch (role) {
        case Role::none: return "";
        case Role::viewer: return "viewer";
        case Role::surveyor: return "surveyor";
        case Role::reviewer: return "reviewer";
        case Role::admin: return "admin";
    }
    return "";
}

std::optional<Role> role_from_name(const std::string& name) {
    for (auto r : {Role::viewer, Role::surveyor, Role::reviewer, Role::admin})
        if (name == role_name(r)) return r;
    return std::nullopt;
}

ParseResult parse_options(const std::vector<std::string>& args) {
    const auto desc = make_description();
    ParseResult result;
    try {
        po::variables_map vm;
        po::store(po::command_line_parser(args).options(desc).run(), vm);
        po::notify(vm);
        if (vm.count("help")) {
            std::ostringstream out;
            out << desc;
            result.message = out.str();
            return result;
        }
        ServerOptions o;
        bool have_tilesets = false, have_db = false, have_port = false;
        if (vm.count("config")) apply_config(vm["config"].as<std::string>(), o, have_tilesets, have_db, have_port);
        if (vm.count("tilesets")) { o.tilesets = vm["tilesets"].as<std::string>(); have_tilesets = true; }
        if (vm.count("db")) { o.db = vm["db"].as<std::string>(); have_db = true; }
        if (vm.count("port")) { o.port = checked_port(vm["port"].as<unsigned>(), "--port"); have_port = true; }
        if (vm.count("host")) o.host = vm["host"].as<std::string>();
        if (vm.count("web")) o.web = vm["web"].as<std::string>();
        if (vm.count("threads")) o.threads = vm["threads"].as<unsigned>();
        if (vm.count("cors-origin")) o.cors_origin = vm["cors-origin"].as<std::string>();
        if (vm.count("max-age")) o.max_age = vm["max-age"].as<unsigned>();
        if (vm.count("quiet")) o.quiet = true;
        for (const char* key : {"rate-read", "rate-write"})
            if (vm.count(key)) {
                const double v = vm[key].as<double>();
                if (!(v >= 0)) throw std::runtime_error(std::string("--") + key + " must be a non-negative number");
                (std::string(key) == "rate-read" ? o.rate_read : o.rate_write) = v;
            }
        for (const char* key : {"request-timeout", "shutdown-timeout"})
            if (vm.count(key)) {
                const unsigned v = vm[key].as<unsigned>();
                if (v == 0) throw std::runtime_error(std::string("--") + key + " must be at least 1 second");
                (std::string(key) == "request-timeout" ? o.request_timeout : o.shutdown_timeout) = v;
            }
        for (const char* key : {"max-connections", "max-body-memory", "work-timeout"})
            if (vm.count(key)) {
                const unsigned v = vm[key].as<unsigned>();
                if (v == 0) throw std::runtime_error(std::string("--") + key + " must be at least 1");
                const std::string k = key;
                (k == "max-connections" ? o.max_connections : k == "max-body-memory" ? o.max_body_memory : o.work_timeout) = v;
            }
        if (vm.count("public-url")) o.public_url = checked_public_url(vm["public-url"].as<std::string>(), "--public-url");
        if (vm.count("vocabulary"))
            for (const auto& v : vm["vocabulary"].as<std::vector<std::string>>()) o.vocabulary.emplace_back(v);
        if (vm.count("public-read")) o.public_read = vm["public-read"].as<bool>();
        if (vm.count("zones")) o.zones = vm["zones"].as<std::string>();
        if (vm.count("tokens")) {
            auto tokens = read_tokens_file(vm["tokens"].as<std::string>());
            o.tokens.insert(o.tokens.end(), tokens.begin(), tokens.end());
        }
        if (!have_tilesets) throw std::runtime_error("missing --tilesets DIR");
        if (!have_port) throw std::runtime_error("missing --port N");
        result.options = std::move(o);
    } catch (const std::exception& e) {
        std::ostringstream out;
        out << "tessera-serve: " << e.what() << "\n\n" << desc;
        result.message = out.str();
        result.exit_code = 2;
    }
    return result;
}

std::vector<std::filesystem::path> default_web_roots() {
    std::vector<std::filesystem::path> out;
    std::error_code ec;
    if (const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec); !ec)
        out.push_back(exe.parent_path().parent_path() / "share/tessera/web");
#ifdef TESSERA_SOURCE_WEB_DIST
    out.emplace_back(TESSERA_SOURCE_WEB_DIST);
#endif
    out.push_back(std::filesystem::absolute("web/dist", ec));
    return out;
}

}  // namespace tessera::server
