cmake_minimum_required(VERSION 3.25)
project(Tessera VERSION 0.1.0 LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(TESSERA_BUILD_TESTS "Build the tests" ON)

# Warnings on for our own targets only (third-party headers are included as SYSTEM).
add_library(tessera_warnings INTERFACE)
target_compile_options(tessera_warnings INTERFACE -Wall -Wextra -Wpedantic -Wno-missing-field-initializers)

find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json REQUIRED)
# meshoptimizer 0.22, Debian 13's source package from Debian's archive (checked by its SHA-256),
# built with the project: with Debian 12's 0.18, a tile simplified from its locked-border LOD input
# (tile_builder.cpp) strayed from the surface along its border (errors 1.7×, one tile 6.5×).
# Offline: -DFETCHCONTENT_SOURCE_DIR_MESHOPTIMIZER=<the unpacked tarball>.
include(FetchContent)
FetchContent_Declare(meshoptimizer
  URL http://deb.debian.org/debian/pool/main/m/meshoptimizer/meshoptimizer_0.22+dfsg.orig.tar.xz
  URL_HASH SHA256=eafe61c2e8840874cb9204f19fc9553d93221f722182ce79c0a1f8d960292470)
FetchContent_GetProperties(meshoptimizer)
if(NOT meshoptimizer_POPULATED)
  FetchContent_Populate(meshoptimizer)
  add_subdirectory(${meshoptimizer_SOURCE_DIR} ${meshoptimizer_BINARY_DIR} EXCLUDE_FROM_ALL)
endif()
add_library(meshoptimizer::meshoptimizer ALIAS meshoptimizer)
find_package(draco REQUIRED)
find_package(TinyGLTF REQUIRED)
find_package(embree 3 REQUIRED)
find_package(CGAL REQUIRED)
find_package(PROJ REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(ZLIB REQUIRED)
find_package(Boost 1.74 REQUIRED COMPONENTS program_options)
find_package(TBB REQUIRED)
find_package(PkgConfig REQUIRED)
# Debian's OpenImageIO CMake config is broken (points at opencv4 and iconvert); pkg-config is not.
pkg_check_modules(OIIO REQUIRED IMPORTED_TARGET OpenImageIO)
pkg_check_modules(STB REQUIRED IMPORTED_TARGET stb)  # stb_rect_pack for atlas packing
# Optional: tessera-build --mpi (Debian: openmpi-bin libopenmpi-dev); without it the build stages
# still run as separate processes (partition / subtrees --shard / merge).
option(TESSERA_MPI "Build tessera-build --mpi when an MPI library is installed" ON)
if(TESSERA_MPI)
  find_package(MPI COMPONENTS C)
endif()

# Safety net (tests/fuzz/README.md). Set here, after meshoptimizer, so that they reach the
# project's own targets only: tiles, builder, server, their tests and the fuzz targets.
option(TESSERA_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(TESSERA_FUZZ "Build the libFuzzer targets of tests/fuzz (clang; implies TESSERA_SANITIZE)" OFF)
if(TESSERA_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "TESSERA_FUZZ needs clang (Debian: clang-14): -DCMAKE_C_COMPILER=clang-14 -DCMAKE_CXX_COMPILER=clang++-14")
  endif()
  set(TESSERA_SANITIZE ON CACHE BOOL "" FORCE)
  # Coverage for libFuzzer in every library; only the fuzz targets link libFuzzer's main.
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(TESSERA_SANITIZE)
  # Any undefined behaviour stops the program, so a test or a fuzz run fails on it.
  set(TESSERA_SANITIZER_FLAGS -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_compile_options(${TESSERA_SANITIZER_FLAGS})
  add_link_options(${TESSERA_SANITIZER_FLAGS})
endif()

add_subdirectory(tiles)
add_subdirectory(builder)
add_subdirectory(server)

if(TESSERA_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(TESSERA_FUZZ)
  enable_testing()
  add_subdirectory(tests/fuzz)
endif()
