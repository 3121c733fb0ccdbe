# libFuzzer targets for every reader (clang only; configured by scripts/fuzz).
foreach(t sensor_toml grs_toml emission_toml scenario_toml study_toml absorption_json plant_json mesh checkpoint)
  add_executable(fuzz_${t} fuzz_${t}.cpp)
  target_link_libraries(fuzz_${t} PRIVATE photocharge::study)
  target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  # assimp runs out of process in the photocharge binary, as in real use (its hangs are timed out).
  target_compile_definitions(fuzz_${t} PRIVATE PHOTOCHARGE_BIN="$<TARGET_FILE:photocharge>")
  add_dependencies(fuzz_${t} photocharge)
endforeach()
