# tessera_builder: the pipeline stages (ingest, partition, simplify, texture, write) as a library,
# so tests call the stages directly; tessera-build is only the command line around it.
file(GLOB BUILDER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
list(REMOVE_ITEM BUILDER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/main.cpp)
add_library(tessera_builder STATIC ${BUILDER_SOURCES})
target_include_directories(tessera_builder PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(tessera_builder
  PUBLIC tessera_tiles
  PRIVATE tessera_warnings meshoptimizer::meshoptimizer embree CGAL::CGAL PkgConfig::OIIO PkgConfig::STB TBB::tbb
          Threads::Threads)

add_executable(tessera-build src/main.cpp)
target_link_libraries(tessera-build PRIVATE tessera_builder tessera_warnings Boost::program_options)
