# Server tests over real HTTP on loopback: tessera-serve runs as a process.
file(GLOB SERVER_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(tessera_server_tests ${SERVER_TEST_SOURCES})
target_link_libraries(tessera_server_tests PRIVATE tessera_server tessera_warnings GTest::gtest_main
                      Boost::boost Threads::Threads)
target_compile_definitions(tessera_server_tests PRIVATE
  TESSERA_SOURCE_DIR="${PROJECT_SOURCE_DIR}" TESSERA_BINARY_DIR="${PROJECT_BINARY_DIR}"
  TESSERA_SERVE_EXE="$<TARGET_FILE:tessera-serve>")
add_dependencies(tessera_server_tests tessera-serve)
# Every test on SQLite; the PostgreSQL-only ones (Pg*) run in the second set below.
gtest_discover_tests(tessera_server_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "-Pg*"
                     PROPERTIES LABELS server)

# The annotation tests once more, against a real PostgreSQL that the pg.server fixture starts in
# a temporary folder and stops afterwards (tests/server/pg_test_server.sh): names end in _pg, each
# test process works in fresh databases of its own. Without PostgreSQL they fail, saying why.
option(TESSERA_POSTGRESQL_TESTS "Run the annotation tests against PostgreSQL too" ON)
if(TESSERA_POSTGRESQL_TESTS AND TARGET PkgConfig::LIBPQ)
  set(PG_TEST_STATE ${CMAKE_CURRENT_BINARY_DIR}/pg-test)
  add_test(NAME pg.server.start COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/pg_test_server.sh start ${PG_TEST_STATE})
  add_test(NAME pg.server.stop COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/pg_test_server.sh stop ${PG_TEST_STATE})
  set_tests_properties(pg.server.start PROPERTIES FIXTURES_SETUP postgresql LABELS server-postgresql TIMEOUT 180)
  set_tests_properties(pg.server.stop PROPERTIES FIXTURES_CLEANUP postgresql LABELS server-postgresql TIMEOUT 120)
  gtest_discover_tests(tessera_server_tests DISCOVERY_TIMEOUT 60 TEST_SUFFIX _pg
                       TEST_FILTER "Atlas.*:Robust.*:Validation.*:MeasureLimits.*:SurfaceMeasureHttp.*:Serve.HealthReportsDbAndTilesets:Pg*-Atlas.VersionOneDatabaseIsMigratedInPlace:Atlas.VersionTwoDatabaseKeepsItsAnnotationsThroughMigrationThree"
                       PROPERTIES LABELS server-postgresql FIXTURES_REQUIRED postgresql
                                  ENVIRONMENT TESSERA_TEST_POSTGRESQL_FILE=${PG_TEST_STATE}/url)
elseif(TESSERA_POSTGRESQL_TESTS)
  add_test(NAME pg.unavailable COMMAND sh -c "echo 'tessera-serve was built without libpq (Debian: apt-get install libpq-dev postgresql), so the annotation tests cannot run against PostgreSQL; configure with -DTESSERA_POSTGRESQL_TESTS=OFF to leave them out' >&2; exit 1")
  set_tests_properties(pg.unavailable PROPERTIES LABELS server-postgresql)
endif()
