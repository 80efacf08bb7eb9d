# tessera-serve: HTTP server for tilesets, the web viewer and (later) the annotation store.
add_library(tessera_server STATIC
  src/options.cpp
  src/database.cpp
  src/mime.cpp
  src/safe_path.cpp
  src/http_semantics.cpp
  src/gzip.cpp
  src/request_handler.cpp
  src/server.cpp)
target_include_directories(tessera_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(tessera_server
  PUBLIC Boost::boost Boost::program_options nlohmann_json::nlohmann_json SQLite::SQLite3 Threads::Threads
  PRIVATE ZLIB::ZLIB tessera_warnings)
target_compile_definitions(tessera_server PRIVATE TESSERA_VERSION="${PROJECT_VERSION}")

add_executable(tessera-serve src/main.cpp)
target_link_libraries(tessera-serve PRIVATE tessera_server tessera_warnings)
