# Benchmarks: built with the project, run by hand (tests/bench/build_bench.sh), never by ctest.
add_executable(tessera_meshopt_ceiling meshopt_ceiling.cpp)
target_link_libraries(tessera_meshopt_ceiling PRIVATE tessera_tiles tessera_warnings meshoptimizer::meshoptimizer)

# tests/bench/annotation_bench.sh: the annotation store at 1 M annotations, over real HTTP, with
# tessera-serve started by the server tests' own helper (tests/server/server_process.hpp).
add_executable(tessera_annotation_bench annotation_bench.cpp)
target_include_directories(tessera_annotation_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests/server)
target_link_libraries(tessera_annotation_bench PRIVATE tessera_server tessera_warnings Boost::boost Threads::Threads)
target_compile_definitions(tessera_annotation_bench PRIVATE TESSERA_SERVE_EXE="$<TARGET_FILE:tessera-serve>")
add_dependencies(tessera_annotation_bench tessera-serve)

# Where a tileset's bytes go per depth (JPEG, Draco geometry, its uvs and skirts): tests/bench/lod_bytes.cpp.
add_executable(tessera_lod_bytes lod_bytes.cpp)
target_link_libraries(tessera_lod_bytes PRIVATE tessera_builder tessera_tiles tessera_warnings nlohmann_json::nlohmann_json)

# The glTF reader whole and streamed, time and peak RSS: tests/bench/gltf_read.cpp.
add_executable(tessera_gltf_read gltf_read.cpp)
target_link_libraries(tessera_gltf_read PRIVATE tessera_tiles tessera_warnings)

# The stages around the LOD (read, partition, open boundary, border edges), time and a hash of
# each result: tests/bench/ingest_bench.cpp.
add_executable(tessera_ingest_bench ingest_bench.cpp)
target_link_libraries(tessera_ingest_bench PRIVATE tessera_builder tessera_warnings TBB::tbb)
