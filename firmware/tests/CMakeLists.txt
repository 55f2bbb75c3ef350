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

# The air model of the host port.
add_executable(test_air test_air.c)
target_link_libraries(test_air PRIVATE locar_air ${CMOCKA_LIBRARY})
target_compile_options(test_air PRIVATE -Wall -Wextra -Wno-unused-parameter)
add_test(NAME test_air COMMAND test_air)

# Multi-node host simulation scenarios (simulated time: each runs well under a second).
add_executable(test_sim test_sim.c)
target_link_libraries(test_sim PRIVATE locar_air ${CMOCKA_LIBRARY})
target_compile_options(test_sim PRIVATE -Wall -Wextra -Wno-unused-parameter)
foreach(scenario five_nodes_discover_within_2s_and_range_within_10cm silent_neighbour_is_evicted_after_the_timeout
        ten_nodes_rate_matches_the_tuwb_table rate_auto_picks_the_period_of_the_table collision_heavy_network_keeps_ranging_without_outliers
        ranging_wish_wakes_idle_neighbours_and_they_fall_back_to_idle reboot_is_announced_and_the_network_recovers
        ss_twr_mode_also_ranges_with_matched_clocks calibrate_removes_the_antenna_delay_offset
        lossy_noisy_air_still_discovers_and_ranges full_table_keeps_the_32_strongest)
  add_test(NAME sim_${scenario} COMMAND test_sim ${scenario})
  set_tests_properties(sim_${scenario} PROPERTIES TIMEOUT 60)
endforeach()

# Bounded fuzz of the AT parser and every other input parser, under ASan + UBSan.
add_executable(fuzz_at fuzz_at.c)
target_link_libraries(fuzz_at PRIVATE locar_air_san)
add_test(NAME fuzz_at COMMAND fuzz_at 300000)
set_tests_properties(fuzz_at PROPERTIES TIMEOUT 60)

# Real-time node processes over pseudo-terminals, started by tools/run_nodes.py (needs python3).
find_program(PYTHON3 python3)
if(PYTHON3)
  add_test(NAME pty_nodes COMMAND ${PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/test_pty_nodes.py ${CMAKE_BINARY_DIR})
  set_tests_properties(pty_nodes PROPERTIES TIMEOUT 60)
endif()

# The ARM build in CI: cross-compile the nRF52832 image, print its size, fail if it does not fit.
add_test(NAME arm_image COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/arm_image.sh ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/nrf52832)
set_tests_properties(arm_image PROPERTIES TIMEOUT 120)

# FORMAT 3 payloads against the contract's own generated code (skipped when locar.v1 is missing).
add_executable(pb_vectors pb_vectors.c)
target_link_libraries(pb_vectors PRIVATE locar_core)
if(PYTHON3)
  add_test(NAME pb_contract COMMAND ${PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/test_pb_contract.py $<TARGET_FILE:pb_vectors>)
  set_tests_properties(pb_contract PROPERTIES TIMEOUT 30 SKIP_RETURN_CODE 77)
endif()

# The T_UWB table compiled into the firmware is what the simulation derives (docs/firmware.md quotes it).
add_test(NAME tuwb_table_reproducible COMMAND locar_sim table --seconds 20 --seed 1 --check)
set_tests_properties(tuwb_table_reproducible PROPERTIES TIMEOUT 120)

# The stdio UART mode: commands on stdin, replies on stdout, exit at end of input.
# The boot line's t_ms is wall time since start: on a loaded machine it is not 0.
add_test(NAME stdio_node COMMAND sh -c "printf 'AT+ID\\r\\nAT+RATE 7\\r\\n' | $<TARGET_FILE:locar_node> --stdio --id 3 | tr -d '\\r' | tr '\\n' '|' | grep -q '^+BOOT:1,[0-9]*,3,0.1.0,power-on,defaults-empty|+ID:3|OK|ERROR RATE: expected'")
set_tests_properties(stdio_node PROPERTIES TIMEOUT 10)
