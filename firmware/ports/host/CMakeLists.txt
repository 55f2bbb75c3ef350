# Host port: the simulated air, the in-process multi-node simulator, the per-process node with a
# pseudo-terminal UART, and the real-time air hub that connects node processes.
add_library(locar_air STATIC air.c simnet.c)
target_include_directories(locar_air PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(locar_air PUBLIC locar_core m)
target_compile_options(locar_air PRIVATE ${LOCAR_WARNINGS} -O2)

add_executable(locar_sim sim_main.c)
target_link_libraries(locar_sim PRIVATE locar_air)
target_compile_options(locar_sim PRIVATE ${LOCAR_WARNINGS} -O2)

# The same air and simulator over the sanitized core, for the fuzz test.
add_library(locar_air_san STATIC air.c simnet.c)
target_include_directories(locar_air_san PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(locar_air_san PUBLIC locar_core_san m)

# Real-time processes: one node per process (pty UART), and the air hub connecting them.
add_executable(locar_node node_main.c)
target_link_libraries(locar_node PRIVATE locar_air)
target_compile_options(locar_node PRIVATE ${LOCAR_WARNINGS} -O2)
add_executable(locar_air_hub air_hub.c)
target_link_libraries(locar_air_hub PRIVATE locar_air)
target_compile_options(locar_air_hub PRIVATE ${LOCAR_WARNINGS} -O2)
