# tessera-serve: HTTP server for tilesets, the web viewer and the annotation store.

# The default vocabulary is compiled in, so the binary needs no data files at run time.
set(TESSERA_VOCABULARY_JSON ${PROJECT_SOURCE_DIR}/configs/vocabulary.json)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${TESSERA_VOCABULARY_JSON})
file(READ ${TESSERA_VOCABULARY_JSON} TESSERA_VOCABULARY_TEXT)
file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/default_vocabulary.cpp
     CONTENT "// Generated from configs/vocabulary.json by server/CMakeLists.txt.\nnamespace tessera::server {\nextern const char* const kDefaultVocabularyJson;\nconst char* const kDefaultVocabularyJson = R\"tessera_vocab(@TESSERA_VOCABULARY_TEXT@)tessera_vocab\";\n}\n"
     @ONLY)
add_library(tessera_server STATIC
  src/options.cpp
  src/database.cpp
  src/mime.cpp
  src/safe_path.cpp
  src/http_semantics.cpp
  src/gzip.cpp
  src/request_handler.cpp
  src/file_cache.cpp
  src/rate_limiter.cpp
  src/server.cpp
  src/vocabulary.cpp
  src/geometry.cpp
  src/annotation.cpp
  src/annotation_store.cpp
  src/sqlite_annotation_store.cpp
  src/annotation_store.cpp
  src/atlas_reports.cpp
  src/annotation_api.cpp
  src/surface_measure.cpp
  src/tile_index.cpp
  src/sha256.cpp
  src/work_deadline.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/default_vocabulary.cpp)
target_include_directories(tessera_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(tessera_server
  PUBLIC Boost::boost Boost::program_options nlohmann_json::nlohmann_json SQLite::SQLite3 Threads::Threads
         tessera_tiles
  PRIVATE ZLIB::ZLIB tessera_warnings)
target_compile_definitions(tessera_server PRIVATE TESSERA_VERSION="${PROJECT_VERSION}")
# The viewer this build serves by default (default_web_roots); only options.cpp needs it.
set_source_files_properties(src/options.cpp PROPERTIES COMPILE_DEFINITIONS TESSERA_SOURCE_WEB_DIST="${PROJECT_SOURCE_DIR}/web/dist")

# The PostgreSQL store (--db postgresql://…) when libpq is found; without it the server is built
# with SQLite only and says so when given a postgresql:// URI.
option(TESSERA_WITH_POSTGRESQL "Build the PostgreSQL annotation store (libpq)" ON)
if(TESSERA_WITH_POSTGRESQL)
  pkg_check_modules(LIBPQ IMPORTED_TARGET GLOBAL libpq)
endif()
if(LIBPQ_FOUND)
  target_sources(tessera_server PRIVATE src/pg_database.cpp src/pg_annotation_store.cpp)
  target_link_libraries(tessera_server PUBLIC PkgConfig::LIBPQ)
  target_compile_definitions(tessera_server PUBLIC TESSERA_WITH_POSTGRESQL)
else()
  message(STATUS "libpq not found (Debian: libpq-dev): tessera-serve is built without the PostgreSQL store")
endif()

add_executable(tessera-serve src/main.cpp)
target_link_libraries(tessera-serve PRIVATE tessera_server tessera_warnings)
