# tessera_tiles: the library both programs share (mesh types, readers, glTF/3D Tiles writing,
# bounding volumes, geometric error, georeferencing).
file(GLOB TILES_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(tessera_tiles STATIC ${TILES_SOURCES})
target_include_directories(tessera_tiles PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# OpenSceneGraph reads .osgb (its plugins, osgdb_osg and osgdb_png, come with the runtime library).
pkg_check_modules(OSG REQUIRED IMPORTED_TARGET GLOBAL openscenegraph-osgDB openscenegraph-osg)
target_link_libraries(tessera_tiles
  PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE tessera_warnings meshoptimizer::meshoptimizer draco::draco TinyGLTF::TinyGLTF
          embree PROJ::proj TBB::tbb Threads::Threads PkgConfig::OSG)
