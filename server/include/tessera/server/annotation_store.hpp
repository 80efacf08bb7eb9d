#pragma once
// Where annotations live. The interface is what the HTTP layer uses; SqliteAnnotationStore is the
// embedded default, and a PostgreSQL store (several replicas) implements the same contract:
// every write is atomic, checks the expected revision, and appends one revision with a snapshot.
#include "tessera/server/annotation.hpp"

#include <cstddef>
#include <filesystem>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace tessera::server {

class Database;

struct AnnotationFilter {
    std::string tileset;
    std::optional<Box3> bbox;                 // intersects the annotation's bounding box
    std::optional<std::set<std::string>> concepts;  // already expanded to narrower terms
    std::string family, campaign, creator;    // empty = any
    int severity_min = 1, severity_max = 5;   // annotations without assessment only when unrestricted
    std::string created_from, created_to;     // ISO 8601 prefixes compared as text, inclusive
    std::string text;                         // substring of descriptions, labels, campaign
    std::vector<Region> within;               // the geometry meets every one of these (tile, zone)
};

struct Revision {
    long revision = 0;
    std::string action;  // create, update, delete, restore
    std::string author;
    std::string at;
    std::string snapshot;  // the annotation JSON after the action
};

// The box a store's spatial index is asked for: the filter's bbox narrowed to its regions' bounds
// (nullopt: neither). `empty` is set when the two do not meet, so nothing can match.
std::optional<Box3> index_box(const AnnotationFilter& filter, bool& empty);
// The exact test after the index: the stored geometry meets every region of the filter.
bool meets_regions(const AnnotationFilter& filter, const AnnotationRecord& record);

enum class WriteStatus { ok, not_found, conflict };

// Thrown by a store whose disk or quota is full (SQLite SQLITE_FULL, PostgreSQL SQLSTATE 53100):
// nothing of the write was kept. The API answers 507.
struct StorageFull : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// One listed annotation as the store keeps it: the reply is written from `listing` as it is
// (append_presented), with no parse and no re-serialisation.
struct StoredAnnotation {
    std::string id, tileset, continues;
    long revision = 0;
    bool point = false;            // points are not measured on the surface
    std::string measured_version;  // the measurement's tilesetVersion, "" when none
    std::string listing;           // stored_listing() of the annotation
};

class AnnotationStore {
public:
    virtual ~AnnotationStore() = default;

    // Inserts revision 1. The id must be new.
    virtual void create(const AnnotationRecord& rec, const std::string& author, const std::string& snapshot) = 0;
    // Replaces the stored state (including `deleted`) if its revision is still `expected`;
    // the stored revision becomes expected + 1.
    virtual WriteStatus replace(const AnnotationRecord& rec, long expected, const std::string& action,
                                const std::string& author, const std::string& snapshot) = 0;
    // Soft-deleted ones too (rec.deleted tells).
    virtual std::optional<AnnotationRecord> get(const std::string& id) = 0;
    // Live annotations matching the filter, oldest first; `total` gets the count of all matches.
    virtual std::vector<AnnotationRecord> find(const AnnotationFilter& filter, std::size_t offset, std::size_t limit,
                                               std::size_t* total) = 0;
    virtual std::vector<Revision> revisions(const std::string& id) = 0;

    // find() as stored rows, for listings. The default converts find()'s records; a store that
    // keeps stored_listing() text (SQLite here; a PostgreSQL store in a text or jsonb column)
    // returns it straight from the page's rows.
    virtual std::vector<StoredAnnotation> find_listing(const AnnotationFilter& filter, std::size_t offset,
                                                       std::size_t limit, std::size_t* total);

    // Removes for good the tileset's annotations deleted (soft) before `before` (an ISO 8601
    // prefix compared as text with the deletion time), with their revisions, and records the
    // purge (author, time, criterion, ids) in the store. Returns the ids removed. The default
    // refuses (std::runtime_error); the operation is one transaction in any store.
    virtual std::vector<std::string> purge(const std::string& tileset, const std::string& before, const std::string& author,
                                           const std::string& at);
    // "ok", or a message saying what is wrong with the database (for /api/health).
    virtual std::string check() = 0;
    // "ok", or why writes fail: a read-only database or filesystem, or a last write that found the
    // storage full (until a later write succeeds).
    virtual std::string check_write() = 0;
};

// The store `database` names: a postgresql:// or postgres:// URI (libpq's connection URI) opens the
// PostgreSQL store, anything else is a SQLite file. Both apply their pending migrations first.
// Throws std::runtime_error saying what is wrong (never with the URI's password).
std::unique_ptr<AnnotationStore> open_annotation_store(const std::string& database);
bool is_postgresql_uri(const std::string& database);

// A store over an open SQLite database that the caller keeps open.
std::unique_ptr<AnnotationStore> make_sqlite_annotation_store(Database& db);
// A store that opens (creating and migrating) the SQLite file and owns it.
std::unique_ptr<AnnotationStore> open_sqlite_annotation_store(const std::filesystem::path& file);

// Bulk import into the SQLite store (benchmarks, other tools' data): every record becomes
// revision 1, with the same rows a create writes, all in one transaction.
struct NewAnnotation {
    AnnotationRecord record;
    std::string author, snapshot;
};
void create_annotations(Database& db, const std::vector<NewAnnotation>& batch);

}  // namespace tessera::server
