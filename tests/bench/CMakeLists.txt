# Benchmarks: built with the project, run by hand (tests/bench/build_bench.sh), never by ctest.
add_executable(tessera_meshopt_ceiling meshopt_ceiling.cpp)
target_link_libraries(tessera_meshopt_ceiling PRIVATE tessera_tiles tessera_warnings meshoptimizer::meshoptimizer)
