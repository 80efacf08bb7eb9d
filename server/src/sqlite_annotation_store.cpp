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
    // Ready to bind and step again (a statement reused for many rows).
    void reset() {
        sqlite3_reset(stmt_);
        sqlite3_clear_bindings(stmt_);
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

constexpr const char* kInsertAnnotation =
    "INSERT INTO annotations(id, tileset, revision, deleted, concept, family, campaign, creator, created, "
    "modified, severity, continues, search_text, geometry_type, length, area, minx, miny, minz, maxx, "
    "maxy, maxz, body) VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)";
constexpr const char* kWriteBox =
    "INSERT OR REPLACE INTO annotation_boxes(seq, minx, maxx, miny, maxy, minz, maxz) VALUES(?,?,?,?,?,?,?)";
constexpr const char* kAppendRevision =
    "INSERT INTO revisions(annotation_seq, revision, action, author, at, snapshot) VALUES(?,?,?,?,?,?)";

void write_box(Statement& s, std::int64_t seq, const AnnotationRecord& r) {
    s.reset();
    s.bind_all({seq, r.box.min[0], r.box.max[0], r.box.min[1], r.box.max[1], r.box.min[2], r.box.max[2]}).step();
}

void append_revision(Statement& s, std::int64_t seq, long revision, const std::string& action, const std::string& author,
                     const std::string& at, const std::string& snapshot) {
    s.reset();
    s.bind_all({seq, static_cast<std::int64_t>(revision), action, author, at, snapshot}).step();
}

// The statements of a create, prepared once for any number of rows in one transaction.
struct Inserter {
    explicit Inserter(sqlite3* db) : db(db), annotation(db, kInsertAnnotation), box(db, kWriteBox), revision(db, kAppendRevision) {}
    void insert(const AnnotationRecord& rec, const std::string& author, const std::string& snapshot) {
        auto values = row_values(rec);
        values[1] = std::int64_t{1};
        values.insert(values.begin(), rec.id);
        annotation.reset();
        annotation.bind_all(values).step();
        const auto seq = sqlite3_last_insert_rowid(db);
        write_box(box, seq, rec);
        append_revision(revision, seq, 1, "create", author, rec.modified, snapshot);
    }
    sqlite3* db;
    Statement annotation, box, revision;
};

class SqliteAnnotationStore final : public AnnotationStore {
public:
    explicit SqliteAnnotationStore(Database& db) : db_(db) {}

    // Writes run on the database's writer thread, batched into group commits; each call returns
    // once its transaction is durable. The revision check happens inside that transaction.
    void create(const AnnotationRecord& rec, const std::string& author, const std::string& snapshot) override {
        db_.write([&](sqlite3* db) { Inserter(db).insert(rec, author, snapshot); });
    }

    WriteStatus replace(const AnnotationRecord& rec, long expected, const std::string& action, const std::string& author,
                        const std::string& snapshot) override {
        auto values = row_values(rec);
        values[1] = static_cast<std::int64_t>(expected + 1);
        WriteStatus status = WriteStatus::ok;
        db_.write([&](sqlite3* db) {
            Statement current(db, "SELECT seq, revision FROM annotations WHERE id = ?");
            current.bind(1, rec.id);
            if (!current.step()) {
                status = WriteStatus::not_found;
                return;
            }
            const auto seq = current.integer(0);
            if (current.integer(1) != expected) {
                status = WriteStatus::conflict;
                return;
            }
            values.push_back(seq);
            Statement update(db,
                             "UPDATE annotations SET tileset=?, revision=?, deleted=?, concept=?, family=?, campaign=?, creator=?, "
                             "created=?, modified=?, severity=?, continues=?, search_text=?, geometry_type=?, length=?, area=?, "
                             "minx=?, miny=?, minz=?, maxx=?, maxy=?, maxz=?, body=? WHERE seq=?");
            update.bind_all(values).step();
            Statement box(db, kWriteBox), revision(db, kAppendRevision);
            write_box(box, seq, rec);
            append_revision(revision, seq, expected + 1, action, author, rec.modified, snapshot);
        });
        return status;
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
        // Regions (tiles, zones) narrow the box the R*Tree is asked for; the exact test follows.
        std::optional<Box3> box = f.bbox;
        for (const auto& region : f.within) {
            const auto b = bounds(region);
            if (!box) box = b;
            else
                for (int k = 0; k < 3; ++k) {
                    box->min[k] = std::max(box->min[k], b.min[k]);
                    box->max[k] = std::min(box->max[k], b.max[k]);
                }
        }
        if (box && (box->min[0] > box->max[0] || box->min[1] > box->max[1] || box->min[2] > box->max[2])) {
            if (total) *total = 0;
            return {};
        }
        if (box) {
            // The R*Tree stores float32 boxes rounded outwards; the exact columns decide. CROSS JOIN
            // makes the R*Tree drive the query: left to itself, SQLite walks every row of the
            // tileset through annotations_tileset and probes the R*Tree for each.
            from = " FROM annotation_boxes b CROSS JOIN annotations a ON a.seq = b.seq";
            where += " AND b.maxx >= ? AND b.minx <= ? AND b.maxy >= ? AND b.miny <= ? AND b.maxz >= ? AND b.minz <= ?"
                     " AND a.maxx >= ? AND a.minx <= ? AND a.maxy >= ? AND a.miny <= ? AND a.maxz >= ? AND a.minz <= ?";
            for (int rep = 0; rep < 2; ++rep)
                for (int k = 0; k < 3; ++k) {
                    args.push_back(box->min[k]);
                    args.push_back(box->max[k]);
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
        if (!f.within.empty()) {
            // Candidates from the index, then the geometry against each region, then the page.
            Statement s(db_.handle(), std::string("SELECT ") + kColumns + from + where + " ORDER BY a.seq");
            s.bind_all(args);
            std::vector<AnnotationRecord> out;
            std::size_t matched = 0;
            while (s.step()) {
                auto r = read_row(s);
                const auto g = stored_geometry(r.json);
                bool in = true;
                for (const auto& region : f.within) in = in && intersects(region, g);
                if (!in) continue;
                if (matched >= offset && out.size() < limit) out.push_back(std::move(r));
                ++matched;
            }
            if (total) *total = matched;
            return out;
        }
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
    Database& db_;
};

}  // namespace

std::unique_ptr<AnnotationStore> make_sqlite_annotation_store(Database& db) {
    return std::make_unique<SqliteAnnotationStore>(db);
}

void create_annotations(Database& db, const std::vector<NewAnnotation>& batch) {
    db.write([&](sqlite3* handle) {
        Inserter inserter(handle);
        for (const auto& a : batch) inserter.insert(a.record, a.author, a.snapshot);
    });
}

}  // namespace tessera::server
