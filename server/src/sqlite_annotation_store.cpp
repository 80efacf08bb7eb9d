#include "tessera/server/annotation_store.hpp"
#include "tessera/server/database.hpp"

#include <nlohmann/json.hpp>
#include <sqlite3.h>

#include <limits>
#include <stdexcept>
#include <variant>

namespace tessera::server {
namespace {

using Value = std::variant<std::int64_t, double, std::string>;

class Statement {
public:
    Statement(sqlite3* db, const std::string& sql) : db_(db) {
        if (sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt_, nullptr) != SQLITE_OK)
            throw std::runtime_error(std::string("annotation store: ") + sqlite3_errmsg(db) + " in: " + sql);
    }
    ~Statement() { sqlite3_finalize(stmt_); }
    Statement(const Statement&) = delete;
    Statement& operator=(const Statement&) = delete;

    Statement& bind(int i, const Value& v) {
        int rc = SQLITE_OK;
        if (auto* n = std::get_if<std::int64_t>(&v)) rc = sqlite3_bind_int64(stmt_, i, *n);
        else if (auto* d = std::get_if<double>(&v)) rc = sqlite3_bind_double(stmt_, i, *d);
        else {
            const auto& s = std::get<std::string>(v);
            rc = sqlite3_bind_text(stmt_, i, s.data(), static_cast<int>(s.size()), SQLITE_TRANSIENT);
        }
        if (rc != SQLITE_OK) throw std::runtime_error(std::string("annotation store: bind: ") + sqlite3_errmsg(db_));
        return *this;
    }
    Statement& bind_all(const std::vector<Value>& values) {
        for (std::size_t i = 0; i < values.size(); ++i) bind(static_cast<int>(i + 1), values[i]);
        return *this;
    }
    bool step() {
        const int rc = sqlite3_step(stmt_);
        if (rc == SQLITE_ROW) return true;
        if (rc == SQLITE_DONE) return false;
        throw std::runtime_error(std::string("annotation store: ") + sqlite3_errmsg(db_));
    }
    std::int64_t integer(int col) const { return sqlite3_column_int64(stmt_, col); }
    double real(int col) const { return sqlite3_column_double(stmt_, col); }
    std::string text(int col) const {
        const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(stmt_, col));
        return p ? std::string(p, static_cast<std::size_t>(sqlite3_column_bytes(stmt_, col))) : std::string();
    }

private:
    sqlite3* db_;
    sqlite3_stmt* stmt_ = nullptr;
};

// Rolls back unless committed, so an exception never leaves a transaction open.
class Transaction {
public:
    explicit Transaction(Database& db) : db_(db) { db_.exec("BEGIN IMMEDIATE"); }
    ~Transaction() {
        if (!done_) sqlite3_exec(db_.handle(), "ROLLBACK", nullptr, nullptr, nullptr);
    }
    void commit() {
        db_.exec("COMMIT");
        done_ = true;
    }

private:
    Database& db_;
    bool done_ = false;
};

constexpr const char* kColumns =
    "a.seq, a.id, a.tileset, a.revision, a.deleted, a.concept, a.family, a.campaign, a.creator, a.created, a.modified, "
    "a.severity, a.continues, a.search_text, a.length, a.area, a.minx, a.miny, a.minz, a.maxx, a.maxy, a.maxz, a.body";

AnnotationRecord read_row(const Statement& s) {
    AnnotationRecord r;
    r.id = s.text(1);
    r.tileset = s.text(2);
    r.revision = static_cast<long>(s.integer(3));
    r.deleted = s.integer(4) != 0;
    r.concept_id = s.text(5);
    r.family = s.text(6);
    r.campaign = s.text(7);
    r.creator = s.text(8);
    r.created = s.text(9);
    r.modified = s.text(10);
    r.severity = static_cast<int>(s.integer(11));
    r.continues = s.text(12);
    r.search_text = s.text(13);
    r.length = s.real(14);
    r.area = s.real(15);
    r.box = {{s.real(16), s.real(17), s.real(18)}, {s.real(19), s.real(20), s.real(21)}};
    r.json = nlohmann::json::parse(s.text(22));
    return r;
}

std::vector<Value> row_values(const AnnotationRecord& r) {
    return {r.tileset, static_cast<std::int64_t>(r.revision), static_cast<std::int64_t>(r.deleted ? 1 : 0), r.concept_id,
            r.family, r.campaign, r.creator, r.created, r.modified, static_cast<std::int64_t>(r.severity), r.continues,
            r.search_text, std::string(r.geometry.kind_name()), r.length, r.area, r.box.min[0], r.box.min[1],
            r.box.min[2], r.box.max[0], r.box.max[1], r.box.max[2], r.json.dump()};
}

class SqliteAnnotationStore final : public AnnotationStore {
public:
    explicit SqliteAnnotationStore(Database& db) : db_(db) {}

    void create(const AnnotationRecord& rec, const std::string& author, const std::string& snapshot) override {
        std::lock_guard lock(db_.mutex());
        Transaction tx(db_);
        auto values = row_values(rec);
        values[1] = std::int64_t{1};
        values.insert(values.begin(), rec.id);
        Statement insert(db_.handle(),
                         "INSERT INTO annotations(id, tileset, revision, deleted, concept, family, campaign, creator, created, "
                         "modified, severity, continues, search_text, geometry_type, length, area, minx, miny, minz, maxx, "
                         "maxy, maxz, body) VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)");
        insert.bind_all(values).step();
        const auto seq = sqlite3_last_insert_rowid(db_.handle());
        write_box(seq, rec);
        append_revision(seq, 1, "create", author, rec.modified, snapshot);
        tx.commit();
    }

    WriteStatus replace(const AnnotationRecord& rec, long expected, const std::string& action, const std::string& author,
                        const std::string& snapshot) override {
        std::lock_guard lock(db_.mutex());
        Transaction tx(db_);
        Statement current(db_.handle(), "SELECT seq, revision FROM annotations WHERE id = ?");
        current.bind(1, rec.id);
        if (!current.step()) return WriteStatus::not_found;
        const auto seq = current.integer(0);
        if (current.integer(1) != expected) return WriteStatus::conflict;
        auto values = row_values(rec);
        values[1] = static_cast<std::int64_t>(expected + 1);
        values.push_back(seq);
        Statement update(db_.handle(),
                         "UPDATE annotations SET tileset=?, revision=?, deleted=?, concept=?, family=?, campaign=?, creator=?, "
                         "created=?, modified=?, severity=?, continues=?, search_text=?, geometry_type=?, length=?, area=?, "
                         "minx=?, miny=?, minz=?, maxx=?, maxy=?, maxz=?, body=? WHERE seq=?");
        update.bind_all(values).step();
        write_box(seq, rec);
        append_revision(seq, expected + 1, action, author, rec.modified, snapshot);
        tx.commit();
        return WriteStatus::ok;
    }

    std::optional<AnnotationRecord> get(const std::string& id) override {
        std::lock_guard lock(db_.mutex());
        Statement s(db_.handle(), std::string("SELECT ") + kColumns + " FROM annotations a WHERE a.id = ?");
        s.bind(1, id);
        if (!s.step()) return std::nullopt;
        return read_row(s);
    }

    std::vector<AnnotationRecord> find(const AnnotationFilter& f, std::size_t offset, std::size_t limit,
                                       std::size_t* total) override {
        std::string where = " WHERE a.tileset = ? AND a.deleted = 0";
        std::vector<Value> args{f.tileset};
        std::string from = " FROM annotations a";
        if (f.bbox) {
            // The R*Tree stores float32 boxes rounded outwards; the exact columns decide.
            from += " JOIN annotation_boxes b ON b.seq = a.seq";
            where += " AND b.maxx >= ? AND b.minx <= ? AND b.maxy >= ? AND b.miny <= ? AND b.maxz >= ? AND b.minz <= ?"
                     " AND a.maxx >= ? AND a.minx <= ? AND a.maxy >= ? AND a.miny <= ? AND a.maxz >= ? AND a.minz <= ?";
            for (int rep = 0; rep < 2; ++rep)
                for (int k = 0; k < 3; ++k) {
                    args.push_back(f.bbox->min[k]);
                    args.push_back(f.bbox->max[k]);
                }
        }
        if (f.concepts) {
            where += " AND a.concept IN (";
            bool first = true;
            for (const auto& c : *f.concepts) {
                where += first ? "?" : ",?";
                first = false;
                args.push_back(c);
            }
            where += ")";
        }
        auto equal = [&](const char* column, const std::string& v) {
            if (v.empty()) return;
            where += std::string(" AND a.") + column + " = ?";
            args.push_back(v);
        };
        equal("family", f.family);
        equal("campaign", f.campaign);
        equal("creator", f.creator);
        if (f.severity_min > 1 || f.severity_max < 5) {
            where += " AND a.severity BETWEEN ? AND ?";
            args.push_back(std::int64_t{f.severity_min});
            args.push_back(std::int64_t{f.severity_max});
        }
        if (!f.created_from.empty()) {
            where += " AND a.created >= ?";
            args.push_back(f.created_from);
        }
        if (!f.created_to.empty()) {
            // Inclusive of the whole day (or second) given: compare on the prefix.
            where += " AND substr(a.created, 1, ?) <= ?";
            args.push_back(static_cast<std::int64_t>(f.created_to.size()));
            args.push_back(f.created_to);
        }
        if (!f.text.empty()) {
            where += " AND instr(a.search_text, ?) > 0";
            args.push_back(f.text);
        }
        std::lock_guard lock(db_.mutex());
        if (total) {
            Statement count(db_.handle(), "SELECT count(*)" + from + where);
            count.bind_all(args);
            count.step();
            *total = static_cast<std::size_t>(count.integer(0));
        }
        Statement s(db_.handle(), std::string("SELECT ") + kColumns + from + where + " ORDER BY a.seq LIMIT ? OFFSET ?");
        args.push_back(static_cast<std::int64_t>(std::min<std::size_t>(limit, std::numeric_limits<std::int64_t>::max())));
        args.push_back(static_cast<std::int64_t>(offset));
        s.bind_all(args);
        std::vector<AnnotationRecord> out;
        while (s.step()) out.push_back(read_row(s));
        return out;
    }

    std::vector<Revision> revisions(const std::string& id) override {
        std::lock_guard lock(db_.mutex());
        Statement s(db_.handle(),
                    "SELECT r.revision, r.action, r.author, r.at, r.snapshot FROM revisions r JOIN annotations a "
                    "ON a.seq = r.annotation_seq WHERE a.id = ? ORDER BY r.revision");
        s.bind(1, id);
        std::vector<Revision> out;
        while (s.step()) out.push_back({static_cast<long>(s.integer(0)), s.text(1), s.text(2), s.text(3), s.text(4)});
        return out;
    }

private:
    void write_box(std::int64_t seq, const AnnotationRecord& r) {
        Statement s(db_.handle(), "INSERT OR REPLACE INTO annotation_boxes(seq, minx, maxx, miny, maxy, minz, maxz) VALUES(?,?,?,?,?,?,?)");
        s.bind_all({seq, r.box.min[0], r.box.max[0], r.box.min[1], r.box.max[1], r.box.min[2], r.box.max[2]}).step();
    }

    void append_revision(std::int64_t seq, long revision, const std::string& action, const std::string& author,
                         const std::string& at, const std::string& snapshot) {
        Statement s(db_.handle(), "INSERT INTO revisions(annotation_seq, revision, action, author, at, snapshot) VALUES(?,?,?,?,?,?)");
        s.bind_all({seq, static_cast<std::int64_t>(revision), action, author, at, snapshot}).step();
    }

    Database& db_;
};

}  // namespace

std::unique_ptr<AnnotationStore> make_sqlite_annotation_store(Database& db) {
    return std::make_unique<SqliteAnnotationStore>(db);
}

}  // namespace tessera::server
