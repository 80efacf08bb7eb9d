#pragma once
// The annotation store on PostgreSQL, for several tessera-serve replicas sharing one database.
// Same contract as the SQLite store: each write is one atomic statement that checks the expected
// revision and appends one revision with its snapshot; bounding boxes are searched through a GiST
// index over cube(min, max) (the cube extension of Debian's postgresql package).
#include "tessera/server/annotation_store.hpp"

#include <memory>
#include <string>

namespace tessera::server {

// Connects, applies pending migrations (see PgDatabase) and returns the store. Throws
// std::runtime_error naming the database (without its password) and what is wrong.
std::unique_ptr<AnnotationStore> make_pg_annotation_store(const std::string& uri);

}  // namespace tessera::server
