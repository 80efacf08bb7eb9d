find_package(GTest REQUIRED)
include(GoogleTest)

# Unit tests of the tiles library and the builder stages.
file(GLOB UNIT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/*.cpp)
add_executable(tessera_unit_tests ${UNIT_SOURCES})
target_link_libraries(tessera_unit_tests PRIVATE tessera_builder tessera_tiles tessera_warnings
                      GTest::gtest_main draco::draco TinyGLTF::TinyGLTF PkgConfig::OSG)
target_compile_definitions(tessera_unit_tests PRIVATE
  TESSERA_SOURCE_DIR="${PROJECT_SOURCE_DIR}" TESSERA_BINARY_DIR="${PROJECT_BINARY_DIR}")
if(MPI_C_FOUND AND MPIEXEC_EXECUTABLE)  # test_stages.cpp also builds under mpirun
  target_compile_definitions(tessera_unit_tests PRIVATE TESSERA_MPIEXEC="${MPIEXEC_EXECUTABLE}")
endif()
gtest_discover_tests(tessera_unit_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit)

# Server tests over real HTTP on loopback, against SQLite and PostgreSQL (see server/).
add_subdirectory(server)

# End-to-end and browser tests: node's test runner against the real programs.
find_program(NODE_EXECUTABLE node)
if(NODE_EXECUTABLE)
  set(E2E_ENV
    "TESSERA_BUILD=$<TARGET_FILE:tessera-build>"
    "TESSERA_SERVE=$<TARGET_FILE:tessera-serve>"
    "TESSERA_SOURCE_DIR=${PROJECT_SOURCE_DIR}"
    "TESSERA_WORK_DIR=${PROJECT_BINARY_DIR}/e2e-work")
  file(GLOB E2E_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/e2e/*.test.mjs)
  foreach(test_file ${E2E_TESTS})
    get_filename_component(test_name ${test_file} NAME_WE)
    add_test(NAME e2e.${test_name}
             COMMAND ${NODE_EXECUTABLE} --test --test-reporter=spec ${test_file}
             WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR})
    set_tests_properties(e2e.${test_name} PROPERTIES ENVIRONMENT "${E2E_ENV}" LABELS e2e TIMEOUT 900)
  endforeach()
endif()
# The viewer's unit tests: node's test runner over web/'s pure modules (npm test; needs npm ci in web/).
find_program(NPM_EXECUTABLE npm)
if(NPM_EXECUTABLE)
  add_test(NAME web.unit COMMAND ${NPM_EXECUTABLE} test --silent WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}/web)
  set_tests_properties(web.unit PROPERTIES LABELS unit TIMEOUT 120)
endif()
add_subdirectory(bench)
