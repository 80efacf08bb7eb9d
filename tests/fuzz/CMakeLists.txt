# libFuzzer targets (README.md here). The project's libraries are already built with coverage and
# the sanitizers (TESSERA_FUZZ in the top-level CMakeLists.txt); the targets add libFuzzer's main.
set(TESSERA_FUZZ_TARGETS read_obj read_ply read_gltf metadata_xml wkt range path annotation_json server_request)
set(TESSERA_FUZZ_TILES_TARGETS read_obj read_ply read_gltf metadata_xml)

foreach(target ${TESSERA_FUZZ_TARGETS})
  add_executable(fuzz_${target} fuzz_${target}.cpp)
  if(target IN_LIST TESSERA_FUZZ_TILES_TARGETS)
    target_link_libraries(fuzz_${target} PRIVATE tessera_tiles tessera_warnings)
  else()
    target_link_libraries(fuzz_${target} PRIVATE tessera_server tessera_warnings)
  endif()
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)

  # Every seed and every kept crash input once more: a fixed crash stays fixed.
  file(GLOB replay CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${target}/*
                                     ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${target}/*)
  if(replay)
    add_test(NAME fuzz.${target}.replay COMMAND fuzz_${target} ${replay})
    set_tests_properties(fuzz.${target}.replay PROPERTIES LABELS fuzz TIMEOUT 300)
  endif()
  # Crash inputs whose fix is still on its way (regressions-pending/README.md): replayed only
  # when asked for, ctest -L fuzz-pending.
  file(GLOB pending CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/regressions-pending/${target}/*)
  if(pending)
    add_test(NAME fuzz.${target}.pending COMMAND fuzz_${target} ${pending})
    set_tests_properties(fuzz.${target}.pending PROPERTIES LABELS fuzz-pending TIMEOUT 300)
  endif()
endforeach()

# What the sanitized test run needs besides the fuzz targets: `cmake --build . --target tessera_fuzz_all`.
add_custom_target(tessera_fuzz_all)
foreach(target ${TESSERA_FUZZ_TARGETS})
  add_dependencies(tessera_fuzz_all fuzz_${target})
endforeach()
if(TARGET tessera_unit_tests)
  add_dependencies(tessera_fuzz_all tessera_unit_tests tessera_server_tests tessera-serve tessera-build)
endif()
