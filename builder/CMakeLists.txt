# tessera_builder: the pipeline stages (ingest, partition, simplify, texture, write) as a library,
# so tests call the stages directly; tessera-build is only the command line around it.
file(GLOB BUILDER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
# The command line's own: its main, MPI, and its operator new (large_allocations.cpp), not the tests'.
list(REMOVE_ITEM BUILDER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/main.cpp ${CMAKE_CURRENT_SOURCE_DIR}/src/mpi.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/src/large_allocations.cpp)
add_library(tessera_builder STATIC ${BUILDER_SOURCES})
target_include_directories(tessera_builder PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(tessera_builder
  PUBLIC tessera_tiles
  PRIVATE tessera_warnings meshoptimizer::meshoptimizer embree CGAL::CGAL PkgConfig::STB TBB::tbb
          Threads::Threads ZLIB::ZLIB ${CMAKE_DL_LIBS})

# Image files through OpenImageIO, in a module loaded on first use (image_codec.hpp): linked in,
# OpenImageIO's ~220 libraries cost every start of tessera-build 0.3 s. Built beside tessera-build.
add_library(tessera_image_codec MODULE codec/image_codec_oiio.cpp)
target_include_directories(tessera_image_codec PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(tessera_image_codec PRIVATE tessera_warnings PkgConfig::OIIO)
set_target_properties(tessera_image_codec PROPERTIES PREFIX "lib" LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
add_dependencies(tessera_builder tessera_image_codec)
target_compile_definitions(tessera_builder PRIVATE TESSERA_IMAGE_CODEC_PATH="$<TARGET_FILE:tessera_image_codec>")

add_executable(tessera-build src/main.cpp src/large_allocations.cpp)
target_link_libraries(tessera-build PRIVATE tessera_builder tessera_warnings Boost::program_options)
if(MPI_C_FOUND)
  target_sources(tessera-build PRIVATE src/mpi.cpp)
  target_link_libraries(tessera-build PRIVATE MPI::MPI_C)
  # The C API only: no C++ bindings (OpenMPI and MPICH would pull them in from mpi.h).
  target_compile_definitions(tessera-build PRIVATE TESSERA_WITH_MPI OMPI_SKIP_MPICXX=1 MPICH_SKIP_MPICXX=1)
  message(STATUS "tessera-build --mpi: with ${MPI_C_LIBRARIES}")
else()
  message(STATUS "tessera-build --mpi: no MPI found (apt-get install openmpi-bin libopenmpi-dev), built without")
endif()
