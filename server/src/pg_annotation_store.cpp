#include "tessera/server/pg_annotation_store.hpp"
#include "tessera/server/pg_database.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <limits>

namespace tessera::server {
namespace {

constexpr const char* kColumns =
    "a.id, a.tileset, a.revision, a.deleted, a.concept, a.family, a.campaign, a.creator, a.created, a.modified, "
    "a.severity, a.continues, a.search_text, a.length, a.area, a.minx, a.miny, a.minz, a.maxx, a.maxy, a.maxz, a.body";

AnnotationRecord read_row(const PgResult& r, int i) {
    AnnotationRecord a;
    a.id = r.text(i, 0);
    a.tileset = r.text(i, 1);
    a.revision = static_cast<long>(r.integer(i, 2));
    a.deleted = r.text(i, 3) == "t";
    a.concept_id = r.text(i, 4);
    a.family = r.text(i, 5);
    a.campaign = r.text(i, 6);
    a.creator = r.text(i, 7);
    a.created = r.text(i, 8);
    a.modified = r.text(i, 9);
    a.severity = static_cast<int>(r.integer(i, 10));
    a.continues = r.text(i, 11);
    a.search_text = r.text(i, 12);
    a.length = r.real(i, 13);
    a.area = r.real(i, 14);
    a.box = {{r.real(i, 15), r.real(i, 16), r.real(i, 17)}, {r.real(i, 18), r.real(i, 19), r.real(i, 20)}};
    a.json = nlohmann::json::parse(r.text(i, 21));
    return a;
}

// $1 … $22: the stored columns from tileset to body (revision and id are bound by the caller).
std::vector<std::string> row_values(const AnnotationRecord& r) {
    return {r.tileset, r.deleted ? "true" : "false", r.concept_id, r.family, r.campaign, r.creator, r.created,
            r.modified, std::to_string(r.severity), r.continues, r.search_text, std::string(r.geometry.kind_name()),
            pg_real(r.length), pg_real(r.area), pg_real(r.box.min[0]), pg_real(r.box.min[1]), pg_real(r.box.min[2]),
            pg_real(r.box.max[0]), pg_real(r.box.max[1]), pg_real(r.box.max[2]), r.json.dump()};
}

class PgAnnotationStore final : public AnnotationStore {
public:
    explicit PgAnnotationStore(const std::string& uri) : db_(uri) {}

    // One statement: the row and its first revision commit together or not at all.
    void create(const AnnotationRecord& rec, const std::string& author, const std::string& snapshot) override {
        auto values = row_values(rec);
        values.insert(values.begin(), rec.id);
        values.push_back(author);
        values.push_back(snapshot);
        db_.lease().exec(
            "WITH a AS (INSERT INTO annotations(id, tileset, revision, deleted, concept, family, campaign, creator, created, "
            "modified, severity, continues, search_text, geometry_type, length, area, minx, miny, minz, maxx, maxy, maxz, body) "
            "VALUES($1, $2, 1, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20, $21, $22) "
            "RETURNING seq) "
            "INSERT INTO revisions(annotation_seq, revision, action, author, at, snapshot) SELECT seq, 1, 'create', $23, $9, $24 FROM a",
            values);
    }

    // The UPDATE only matches the expected revision; a racing writer waits for the row lock and
    // then finds the revision moved on, so of racing edits (on any replica) exactly one wins.
    WriteStatus replace(const AnnotationRecord& rec, long expected, const std::string& action, const std::string& author,
                        const std::string& snapshot) override {
        auto values = row_values(rec);
        values.insert(values.begin(), rec.id);
        values.push_back(std::to_string(expected));
        values.push_back(std::to_string(expected + 1));
        values.push_back(action);
        values.push_back(author);
        values.push_back(snapshot);
        auto conn = db_.lease();
        const auto written = conn.exec(
            "WITH u AS (UPDATE annotations SET tileset=$2, revision=$24::bigint, deleted=$3, concept=$4, family=$5, campaign=$6, "
            "creator=$7, created=$8, modified=$9, severity=$10, continues=$11, search_text=$12, geometry_type=$13, length=$14, "
            "area=$15, minx=$16, miny=$17, minz=$18, maxx=$19, maxy=$20, maxz=$21, body=$22 "
            "WHERE id = $1 AND revision = $23::bigint RETURNING seq) "
            "INSERT INTO revisions(annotation_seq, revision, action, author, at, snapshot) "
            "SELECT seq, $24::bigint, $25, $26, $9, $27 FROM u",
            values);
        if (written.affected() == 1) return WriteStatus::ok;
        return conn.exec("SELECT 1 FROM annotations WHERE id = $1", {rec.id}).rows() ? WriteStatus::conflict : WriteStatus::not_found;
    }

    std::optional<AnnotationRecord> get(const std::string& id) override {
        const auto r = db_.lease().exec(std::string("SELECT ") + kColumns + " FROM annotations a WHERE a.id = $1", {id});
        if (r.rows() == 0) return std::nullopt;
        return read_row(r, 0);
    }

    std::vector<AnnotationRecord> find(const AnnotationFilter& f, std::size_t offset, std::size_t limit,
                                       std::size_t* total) override {
        // Each call numbers its value; calls stay in statements of their own, as the operands of
        // one + are evaluated in no fixed order.
        std::vector<std::string> args;
        auto arg = [&](std::string v) {
            args.push_back(std::move(v));
            return "$" + std::to_string(args.size());
        };
        std::string where = " WHERE a.tileset = " + arg(f.tileset) + " AND NOT a.deleted";
        bool empty = false;
        const auto box = index_box(f, empty);
        if (empty) {
            if (total) *total = 0;
            return {};
        }
        if (box) {
            // The GiST index on cube(min, max) answers this (float8 corners: exact, touching counts).
            std::string corners[2];
            for (int c = 0; c < 2; ++c)
                for (int k = 0; k < 3; ++k) {
                    const auto n = arg(pg_real(c == 0 ? box->min[k] : box->max[k]));
                    corners[c] += (k ? ", " : "") + n;
                }
            where += " AND cube(ARRAY[a.minx, a.miny, a.minz], ARRAY[a.maxx, a.maxy, a.maxz]) && cube(ARRAY[" + corners[0] +
                     "]::float8[], ARRAY[" + corners[1] + "]::float8[])";
        }
        if (f.concepts) {
            std::string list;
            for (const auto& c : *f.concepts) list += (list.empty() ? "" : ", ") + arg(c);
            where += list.empty() ? " AND false" : " AND a.concept IN (" + list + ")";
        }
        auto equal = [&](const char* column, const std::string& v) {
            if (!v.empty()) where += std::string(" AND a.") + column + " = " + arg(v);
        };
        equal("family", f.family);
        equal("campaign", f.campaign);
        equal("creator", f.creator);
        if (f.severity_min > 1 || f.severity_max < 5) {
            const auto lo = arg(std::to_string(f.severity_min));
            const auto hi = arg(std::to_string(f.severity_max));
            where += " AND a.severity BETWEEN " + lo + "::integer AND " + hi + "::integer";
        }
        // Dates compare byte by byte as in SQLite, whatever the database's collation.
        if (!f.created_from.empty()) where += " AND a.created COLLATE \"C\" >= " + arg(f.created_from);
        if (!f.created_to.empty()) {
            const auto length = arg(std::to_string(f.created_to.size()));
            const auto to = arg(f.created_to);
            where += " AND substr(a.created, 1, " + length + "::integer) COLLATE \"C\" <= " + to;
        }
        if (!f.text.empty()) where += " AND strpos(a.search_text, " + arg(f.text) + ") > 0";

        auto conn = db_.lease();
        std::vector<AnnotationRecord> out;
        if (!f.within.empty()) {
            // Candidates from the index, then the geometry against each region, then the page.
            const auto r = conn.exec(std::string("SELECT ") + kColumns + " FROM annotations a" + where + " ORDER BY a.seq", args);
            std::size_t matched = 0;
            for (int i = 0; i < r.rows(); ++i) {
                auto rec = read_row(r, i);
                if (!meets_regions(f, rec)) continue;
                if (matched >= offset && out.size() < limit) out.push_back(std::move(rec));
                ++matched;
            }
            if (total) *total = matched;
            return out;
        }
        if (total) *total = static_cast<std::size_t>(conn.exec("SELECT count(*) FROM annotations a" + where, args).integer(0, 0));
        const auto page = arg(std::to_string(std::min<std::size_t>(limit, std::numeric_limits<std::int64_t>::max())));
        const auto skip = arg(std::to_string(offset));
        const auto r = conn.exec(std::string("SELECT ") + kColumns + " FROM annotations a" + where + " ORDER BY a.seq LIMIT " +
                                     page + "::bigint OFFSET " + skip + "::bigint",
                                 args);
        for (int i = 0; i < r.rows(); ++i) out.push_back(read_row(r, i));
        return out;
    }

    std::vector<Revision> revisions(const std::string& id) override {
        const auto r = db_.lease().exec(
            "SELECT r.revision, r.action, r.author, r.at, r.snapshot FROM revisions r JOIN annotations a "
            "ON a.seq = r.annotation_seq WHERE a.id = $1 ORDER BY r.revision",
            {id});
        std::vector<Revision> out;
        for (int i = 0; i < r.rows(); ++i)
            out.push_back({static_cast<long>(r.integer(i, 0)), r.text(i, 1), r.text(i, 2), r.text(i, 3), r.text(i, 4)});
        return out;
    }

    // One transaction: the deleted annotations are locked, their revisions and rows removed, the
    // purge recorded. A failure leaves the transaction open, so the lease drops the connection
    // and PostgreSQL rolls it back.
    std::vector<std::string> purge(const std::string& tileset, const std::string& before, const std::string& author,
                                   const std::string& at) override {
        auto conn = db_.lease();
        conn.exec("BEGIN");
        const auto doomed = conn.exec(
            "SELECT seq, id FROM annotations WHERE tileset = $1 AND deleted AND modified COLLATE \"C\" < $2 ORDER BY seq FOR UPDATE",
            {tileset, before});
        std::vector<std::string> ids;
        for (int i = 0; i < doomed.rows(); ++i) {
            const auto seq = doomed.text(i, 0);
            conn.exec("DELETE FROM revisions WHERE annotation_seq = $1", {seq});
            conn.exec("DELETE FROM annotations WHERE seq = $1", {seq});
            ids.push_back(doomed.text(i, 1));
        }
        conn.exec("INSERT INTO purges(at, author, tileset, deleted_before, ids) VALUES($1, $2, $3, $4, $5)",
                  {at, author, tileset, before, nlohmann::json(ids).dump()});
        conn.exec("COMMIT");
        return ids;
    }

    std::string check() override { return db_.check(); }
    std::string check_write() override { return db_.check_write(); }

private:
    PgDatabase db_;
};

}  // namespace

std::unique_ptr<AnnotationStore> make_pg_annotation_store(const std::string& uri) {
    return std::make_unique<PgAnnotationStore>(uri);
}

}  // namespace tessera::server
