find_library(CMOCKA_LIBRARY cmocka REQUIRED)

set(LOCAR_UNIT_TESTS test_crc test_at test_settings test_neighbors test_twr test_report test_sched_power_advert
    test_node)
foreach(t ${LOCAR_UNIT_TESTS})
  add_executable(${t} ${t}.c)
  target_link_libraries(${t} PRIVATE locar_core ${CMOCKA_LIBRARY})
  target_compile_options(${t} PRIVATE -Wall -Wextra -Wno-unused-parameter)
  add_test(NAME ${t} COMMAND ${t})
  set_tests_properties(${t} PROPERTIES TIMEOUT 30)
endforeach()
