#include "tessera/server/annotation_store.hpp"
#include "tessera/server/database.hpp"

#include <nlohmann/json.hpp>
#include <sqlite3.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>
#include <variant>

namespace tessera::server {
namespace {

using Value = std::variant<std::int64_t, double, std::string>;

[[noreturn]] void fail_sqlite(sqlite3* db, const std::string& what) {
    const std::string message = "annotation store: " + what + sqlite3_errmsg(db);
    if ((sqlite3_errcode(db) & 0xff) == SQLITE_FULL) throw StorageFull(message);
    throw std::runtime_error(message);
}

class Statement {
public:
    Statement(sqlite3* db, const std::string& sql) : db_(db) {
        if (sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt_, nullptr) != SQLITE_OK)
            fail_sqlite(db, "in " + sql + ": ");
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
        if (rc != SQLITE_OK) fail_sqlite(db_, "bind: ");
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
        fail_sqlite(db_, "");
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
    "a.severity, a.continues, a.search_text, a.length, a.area, a.minx, a.miny, a.minz, a.maxx, a.maxy, a.maxz, a.wkt, d.listing";
constexpr const char* kRecordBySeq = " FROM annotations a JOIN annotation_documents d ON d.seq = a.seq WHERE a.seq = ?";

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
    r.geometry = parse_wkt(s.text(22));
    r.json = record_json(s.text(23), r.continues);
    return r;
}

std::string measured_version(const AnnotationRecord& r) {
    const auto it = r.json.find("measurement");
    return it == r.json.end() ? std::string() : it->value("tilesetVersion", "");
}

// The annotations row after the id (and before the seq, in an update).
std::vector<Value> row_values(const AnnotationRecord& r) {
    return {r.tileset, static_cast<std::int64_t>(r.revision), static_cast<std::int64_t>(r.deleted ? 1 : 0), r.concept_id,
            r.family, r.campaign, r.creator, r.created, r.modified, static_cast<std::int64_t>(r.severity), r.continues,
            r.search_text, std::string(r.geometry.kind_name()), r.length, r.area, r.box.min[0], r.box.min[1],
            r.box.min[2], r.box.max[0], r.box.max[1], r.box.max[2], measured_version(r), to_wkt(r.geometry)};
}

constexpr const char* kInsertAnnotation =
    "INSERT INTO annotations(id, tileset, revision, deleted, concept, family, campaign, creator, created, "
    "modified, severity, continues, search_text, geometry_type, length, area, minx, miny, minz, maxx, "
    "maxy, maxz, measured_version, wkt) VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)";
constexpr const char* kUpdateAnnotation =
    "UPDATE annotations SET tileset=?, revision=?, deleted=?, concept=?, family=?, campaign=?, creator=?, created=?, "
    "modified=?, severity=?, continues=?, search_text=?, geometry_type=?, length=?, area=?, minx=?, miny=?, minz=?, "
    "maxx=?, maxy=?, maxz=?, measured_version=?, wkt=? WHERE seq=?";
constexpr const char* kWriteDocument = "INSERT OR REPLACE INTO annotation_documents(seq, listing) VALUES(?,?)";
constexpr const char* kAppendRevision =
    "INSERT INTO revisions(annotation_seq, revision, action, author, at, snapshot) VALUES(?,?,?,?,?,?)";

// A record as the store writes it, made on the caller's thread before the write joins the
// writer's queue: its JSON and WKT text are ready, so the writer only binds and steps.
struct StoredRow {
    explicit StoredRow(const AnnotationRecord& r) : record(r), values(row_values(r)), listing(stored_listing(r)) {}
    const AnnotationRecord& record;
    std::vector<Value> values;
    std::string listing;
};

// The statements of a create or a replace (the annotations row, its JSON, the revision; the
// row's triggers keep its box in the R*Tree), prepared once for any number of annotations in one
// transaction.
struct Writer {
    explicit Writer(sqlite3* db)
        : db(db), insert_annotation(db, kInsertAnnotation), document(db, kWriteDocument), revision(db, kAppendRevision) {}

    void insert(const StoredRow& row, const std::string& author, const std::string& snapshot) {
        insert_annotation.reset();
        insert_annotation.bind(1, row.record.id);
        for (std::size_t i = 0; i < row.values.size(); ++i)
            insert_annotation.bind(static_cast<int>(i + 2), i == 1 ? Value(std::int64_t{1}) : row.values[i]);
        insert_annotation.step();
        write_rest(sqlite3_last_insert_rowid(db), row, 1, "create", author, snapshot);
    }
    void write_rest(std::int64_t seq, const StoredRow& row, long revision_number, const std::string& action,
                    const std::string& author, const std::string& snapshot) {
        document.reset();
        document.bind(1, seq).bind(2, row.listing).step();
        revision.reset();
        revision.bind_all({seq, static_cast<std::int64_t>(revision_number), action, author, row.record.modified, snapshot}).step();
    }
    sqlite3* db;
    Statement insert_annotation, document, revision;
};

// A read transaction on a pooled connection: the count and the page see one committed state.
class Snapshot {
public:
    explicit Snapshot(Database& db) : lease_(db.read()) { exec("BEGIN"); }
    ~Snapshot() { sqlite3_exec(lease_.get(), "COMMIT", nullptr, nullptr, nullptr); }
    Snapshot(const Snapshot&) = delete;
    Snapshot& operator=(const Snapshot&) = delete;
    sqlite3* get() const { return lease_.get(); }

private:
    void exec(const char* sql) {
        if (sqlite3_exec(lease_.get(), sql, nullptr, nullptr, nullptr) != SQLITE_OK)
            fail_sqlite(lease_.get(), "");
    }
    Database::ReadLease lease_;
};

// The SQL of a filter: the R*Tree drives it when there is a box (the filter's or a region's).
struct Query {
    std::string from = " FROM annotations a";
    std::string where = " WHERE a.tileset = ? AND a.deleted = 0";
    std::vector<Value> args;
    std::optional<Box3> box;   // the R*Tree drives the query
    bool only_tileset = true;  // no condition but the tileset: the live count answers `total`
    bool only_box = true;      // no condition but the tileset and the box: the R*Tree answers alone
    bool empty = false;        // the regions' bounds do not meet, or the tileset has no live annotation
};

// tileset_id: the tileset's dimension in the R*Tree (tileset_ids), if it has one.
Query query_of(const AnnotationFilter& f, std::optional<std::int64_t> tileset_id) {
    Query q;
    q.args.push_back(f.tileset);
    // Regions (tiles, zones) narrow the box the R*Tree is asked for; the exact test follows.
    q.box = index_box(f, q.empty);
    if (q.box && !tileset_id) q.empty = true;
    if (q.empty) return q;
    auto add = [&](const std::string& condition) {
        q.where += condition;
        q.only_tileset = q.only_box = false;
    };
    if (q.box) {
        // The R*Tree stores float32 boxes rounded outwards; the exact columns decide. CROSS JOIN
        // makes the R*Tree drive the query: left to itself, SQLite walks every row of the
        // tileset through annotations_tileset and probes the R*Tree for each.
        q.from = " FROM annotation_boxes b CROSS JOIN annotations a ON a.seq = b.seq";
        q.where += " AND b.maxt >= ? AND b.mint <= ?"
                   " AND b.maxx >= ? AND b.minx <= ? AND b.maxy >= ? AND b.miny <= ? AND b.maxz >= ? AND b.minz <= ?"
                   " AND a.maxx >= ? AND a.minx <= ? AND a.maxy >= ? AND a.miny <= ? AND a.maxz >= ? AND a.minz <= ?";
        q.only_tileset = false;
        q.args.push_back(*tileset_id);
        q.args.push_back(*tileset_id);
        for (int rep = 0; rep < 2; ++rep)
            for (int k = 0; k < 3; ++k) {
                q.args.push_back(q.box->min[k]);
                q.args.push_back(q.box->max[k]);
            }
    }
    if (f.concepts) {
        std::string in = " AND a.concept IN (";
        bool first = true;
        for (const auto& c : *f.concepts) {
            in += first ? "?" : ",?";
            first = false;
            q.args.push_back(c);
        }
        add(in + ")");
    }
    auto equal = [&](const char* column, const std::string& v) {
        if (v.empty()) return;
        add(std::string(" AND a.") + column + " = ?");
        q.args.push_back(v);
    };
    equal("family", f.family);
    equal("campaign", f.campaign);
    equal("creator", f.creator);
    if (f.severity_min > 1 || f.severity_max < 5) {
        add(" AND a.severity BETWEEN ? AND ?");
        q.args.push_back(std::int64_t{f.severity_min});
        q.args.push_back(std::int64_t{f.severity_max});
    }
    if (!f.created_from.empty()) {
        add(" AND a.created >= ?");
        q.args.push_back(f.created_from);
    }
    if (!f.created_to.empty()) {
        // Inclusive of the whole day (or second) given: compare on the prefix.
        add(" AND substr(a.created, 1, ?) <= ?");
        q.args.push_back(static_cast<std::int64_t>(f.created_to.size()));
        q.args.push_back(f.created_to);
    }
    if (!f.text.empty()) {
        add(" AND instr(a.search_text, ?) > 0");
        q.args.push_back(f.text);
    }
    return q;
}

std::optional<std::int64_t> tileset_id(sqlite3* db, const std::string& tileset) {
    Statement s(db, "SELECT id FROM tileset_ids WHERE name = ?");
    s.bind(1, tileset);
    if (!s.step()) return std::nullopt;
    return s.integer(0);
}

// The live annotations of the tileset whose boxes meet `box`, from the R*Tree alone: their
// count and the seqs [offset, offset + limit) of them, oldest first. SQLite rounds its float32
// boxes outwards by less than 2^-21 of a value (it scales by 1 ∓ 2^-23, then rounds). So with
// S = 2^-19 (|min| + |max|) of the query in each dimension, a stored box that meets the query
// shrunk by S meets the query exactly: the index's answer to the shrunk query is certain, and
// reads nothing but row ids. What else meets the query lies in the six slabs of width S inside
// its faces (boxes within tens of µm of a face; any non-finite one): those few are decided by
// the exact columns of their rows.
std::vector<std::int64_t> index_matches(sqlite3* db, std::int64_t tileset_id, const Box3& box, std::size_t offset,
                                        std::size_t limit, std::size_t& total) {
    std::array<double, 3> lo{}, hi{};  // the shrunk query: maxx >= lo, minx <= hi
    for (int k = 0; k < 3; ++k) {
        const double margin = 0x1p-19 * (std::abs(box.min[k]) + std::abs(box.max[k])) + 1e-300;
        lo[k] = box.min[k] + margin;
        hi[k] = box.max[k] - margin;
    }
    constexpr const char* kQuery = "SELECT seq FROM annotation_boxes WHERE maxt >= ?1 AND mint <= ?1"
                                   " AND maxx >= ?2 AND minx <= ?3 AND maxy >= ?4 AND miny <= ?5 AND maxz >= ?6 AND minz <= ?7";
    std::vector<std::int64_t> out;
    Statement certain(db, kQuery);
    certain.bind_all({tileset_id, lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]});
    while (certain.step()) out.push_back(certain.integer(0));
    // The slabs: in the query, and outside the shrunk query on one side of one dimension.
    const char* const sides[] = {" AND maxx < ?8", " AND minx > ?8", " AND maxy < ?8", " AND miny > ?8", " AND maxz < ?8", " AND minz > ?8"};
    std::vector<std::int64_t> near;
    for (int side = 0; side < 6; ++side) {
        Statement slab(db, std::string(kQuery) + sides[side]);
        slab.bind_all({tileset_id, box.min[0], box.max[0], box.min[1], box.max[1], box.min[2], box.max[2],
                       side % 2 ? hi[std::size_t(side / 2)] : lo[std::size_t(side / 2)]});
        while (slab.step()) near.push_back(slab.integer(0));
    }
    std::sort(near.begin(), near.end());
    near.erase(std::unique(near.begin(), near.end()), near.end());
    if (!near.empty()) {
        Statement exact(db, "SELECT 1 FROM annotations WHERE seq = ? AND maxx >= ? AND minx <= ? AND maxy >= ? AND miny <= ?"
                            " AND maxz >= ? AND minz <= ?");
        for (const auto seq : near) {
            exact.reset();
            exact.bind_all({seq, box.min[0], box.max[0], box.min[1], box.max[1], box.min[2], box.max[2]});
            if (exact.step()) out.push_back(seq);
        }
    }
    // Only the page needs an order: the smallest offset + limit seqs, sorted.
    total = out.size();
    const std::size_t first = std::min(offset, out.size()), last = first + std::min(limit, out.size() - first);
    std::nth_element(out.begin(), out.begin() + static_cast<std::ptrdiff_t>(last), out.end());
    std::sort(out.begin(), out.begin() + static_cast<std::ptrdiff_t>(last));
    return {out.begin() + static_cast<std::ptrdiff_t>(first), out.begin() + static_cast<std::ptrdiff_t>(last)};
}

// The seqs of the matches [offset, offset + limit), oldest first, and the count of all matches.
// Only the narrow annotations rows are read: the JSON of the page is fetched after, by seq.
std::vector<std::int64_t> page_seqs(sqlite3* db, const AnnotationFilter& f, std::size_t offset, std::size_t limit,
                                    std::size_t* total) {
    std::optional<std::int64_t> id;
    if (f.bbox || !f.within.empty()) id = tileset_id(db, f.tileset);
    auto q = query_of(f, id);
    std::vector<std::int64_t> out;
    std::size_t matched = 0;
    if (q.empty) {
        if (total) *total = 0;
        return out;
    }
    auto keep = [&](std::int64_t seq) {
        if (matched >= offset && out.size() < limit) out.push_back(seq);
        ++matched;
    };
    if (!f.within.empty()) {
        // Candidates from the index, then each one's stored geometry against every region.
        Statement s(db, "SELECT a.seq, a.wkt" + q.from + q.where + " ORDER BY a.seq");
        s.bind_all(q.args);
        while (s.step()) {
            const auto g = parse_wkt(s.text(1));
            bool in = true;
            for (const auto& region : f.within) in = in && intersects(region, g);
            if (in) keep(s.integer(0));
        }
    } else if (q.box && q.only_box) {
        out = index_matches(db, *id, *q.box, offset, limit, matched);
    } else if (q.box) {
        // The R*Tree's matches are few next to the tileset; one pass counts them and keeps the page.
        Statement s(db, "SELECT a.seq" + q.from + q.where + " ORDER BY a.seq");
        s.bind_all(q.args);
        while (s.step()) keep(s.integer(0));
    } else {
        if (total) {
            Statement count(db, q.only_tileset ? "SELECT coalesce((SELECT live FROM tileset_counts WHERE tileset = ?), 0)"
                                               : "SELECT count(*)" + q.from + q.where);
            count.bind_all(q.only_tileset ? std::vector<Value>{f.tileset} : q.args);
            count.step();
            matched = static_cast<std::size_t>(count.integer(0));
        }
        Statement s(db, "SELECT a.seq" + q.from + q.where + " ORDER BY a.seq LIMIT ? OFFSET ?");
        q.args.push_back(static_cast<std::int64_t>(std::min<std::size_t>(limit, std::numeric_limits<std::int64_t>::max())));
        q.args.push_back(static_cast<std::int64_t>(std::min<std::size_t>(offset, std::numeric_limits<std::int64_t>::max())));
        s.bind_all(q.args);
        while (s.step()) out.push_back(s.integer(0));
    }
    if (total) *total = matched;
    return out;
}

class SqliteAnnotationStore final : public AnnotationStore {
public:
    explicit SqliteAnnotationStore(Database& db) : db_(db) {}
    // Owns the database: it lives exactly as long as the store.
    explicit SqliteAnnotationStore(std::unique_ptr<Database> db) : owned_(std::move(db)), db_(*owned_) {}

    // Writes run on the database's writer thread, batched into group commits; each call returns
    // once its transaction is durable. The revision check happens inside that transaction.
    void create(const AnnotationRecord& rec, const std::string& author, const std::string& snapshot) override {
        const StoredRow row(rec);
        db_.write([&](sqlite3* db) { Writer(db).insert(row, author, snapshot); });
    }

    WriteStatus replace(const AnnotationRecord& rec, long expected, const std::string& action, const std::string& author,
                        const std::string& snapshot) override {
        const StoredRow row(rec);
        auto values = row.values;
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
            Statement(db, kUpdateAnnotation).bind_all(values).step();
            Writer(db).write_rest(seq, row, expected + 1, action, author, snapshot);
        });
        return status;
    }

    std::optional<AnnotationRecord> get(const std::string& id) override {
        const auto lease = db_.read();
        Statement s(lease.get(), std::string("SELECT ") + kColumns +
                                     " FROM annotations a JOIN annotation_documents d ON d.seq = a.seq WHERE a.id = ?");
        s.bind(1, id);
        if (!s.step()) return std::nullopt;
        return read_row(s);
    }

    std::vector<AnnotationRecord> find(const AnnotationFilter& f, std::size_t offset, std::size_t limit,
                                       std::size_t* total) override {
        Snapshot snapshot(db_);
        const auto seqs = page_seqs(snapshot.get(), f, offset, limit, total);
        Statement s(snapshot.get(), std::string("SELECT ") + kColumns + kRecordBySeq);
        std::vector<AnnotationRecord> out;
        out.reserve(seqs.size());
        for (const auto seq : seqs) {
            s.reset();
            if (s.bind(1, seq).step()) out.push_back(read_row(s));
        }
        return out;
    }

    std::vector<StoredAnnotation> find_listing(const AnnotationFilter& f, std::size_t offset, std::size_t limit,
                                               std::size_t* total) override {
        Snapshot snapshot(db_);
        const auto seqs = page_seqs(snapshot.get(), f, offset, limit, total);
        Statement s(snapshot.get(), std::string("SELECT a.id, a.tileset, a.continues, a.revision, a.geometry_type, "
                                                "a.measured_version, d.listing") + kRecordBySeq);
        std::vector<StoredAnnotation> out;
        out.reserve(seqs.size());
        for (const auto seq : seqs) {
            s.reset();
            if (s.bind(1, seq).step())
                out.push_back({s.text(0), s.text(1), s.text(2), static_cast<long>(s.integer(3)), s.text(4) == "Point", s.text(5),
                               s.text(6)});
        }
        return out;
    }

    std::vector<Revision> revisions(const std::string& id) override {
        const auto lease = db_.read();
        Statement s(lease.get(),
                    "SELECT r.revision, r.action, r.author, r.at, r.snapshot FROM revisions r JOIN annotations a "
                    "ON a.seq = r.annotation_seq WHERE a.id = ? ORDER BY r.revision");
        s.bind(1, id);
        std::vector<Revision> out;
        while (s.step()) out.push_back({static_cast<long>(s.integer(0)), s.text(1), s.text(2), s.text(3), s.text(4)});
        return out;
    }

    std::vector<std::string> purge(const std::string& tileset, const std::string& before, const std::string& author,
                                   const std::string& at) override {
        std::vector<std::string> ids;
        db_.write([&](sqlite3* db) {
            ids.clear();
            Statement doomed(db, "SELECT seq, id FROM annotations WHERE tileset = ? AND deleted = 1 AND modified < ? ORDER BY seq");
            doomed.bind_all({tileset, before});
            std::vector<std::int64_t> seqs;
            while (doomed.step()) {
                seqs.push_back(doomed.integer(0));
                ids.push_back(doomed.text(1));
            }
            // Revisions first: their trigger lets them go only while the annotation is a deleted one.
            Statement revisions(db, "DELETE FROM revisions WHERE annotation_seq = ?"),
                document(db, "DELETE FROM annotation_documents WHERE seq = ?"), annotation(db, "DELETE FROM annotations WHERE seq = ?");
            for (const auto seq : seqs)
                for (auto* s : {&revisions, &document, &annotation}) {
                    s->reset();
                    s->bind(1, seq).step();
                }
            Statement(db, "INSERT INTO purges(at, author, tileset, deleted_before, ids) VALUES(?,?,?,?,?)")
                .bind_all({at, author, tileset, before, nlohmann::json(ids).dump()})
                .step();
        });
        return ids;
    }
    std::string check() override { return db_.check(); }
    std::string check_write() override { return db_.check_write(); }

private:
    std::unique_ptr<Database> owned_;  // null when the caller keeps the database open
    Database& db_;
};

}  // namespace

std::unique_ptr<AnnotationStore> make_sqlite_annotation_store(Database& db) {
    return std::make_unique<SqliteAnnotationStore>(db);
}

std::unique_ptr<AnnotationStore> open_sqlite_annotation_store(const std::filesystem::path& file) {
    return std::make_unique<SqliteAnnotationStore>(std::make_unique<Database>(file));
}

void create_annotations(Database& db, const std::vector<NewAnnotation>& batch) {
    std::vector<StoredRow> rows;
    rows.reserve(batch.size());
    for (const auto& a : batch) rows.emplace_back(a.record);
    db.write([&](sqlite3* handle) {
        Writer writer(handle);
        for (std::size_t i = 0; i < batch.size(); ++i) writer.insert(rows[i], batch[i].author, batch[i].snapshot);
    });
}

}  // namespace tessera::server
