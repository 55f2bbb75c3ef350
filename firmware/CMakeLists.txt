# LocAR firmware. The default (host) build compiles the portable core, the host port (one process per
# node, simulated air), every unit test and the multi-node simulation tests; ctest also cross-builds the
# nRF52832 image (test "arm_image") and fails when it does not fit the chip.
cmake_minimum_required(VERSION 3.16)
project(locar_firmware C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Debug)
endif()

include(${CMAKE_CURRENT_SOURCE_DIR}/core/sources.cmake)
set(LOCAR_WARNINGS -Wall -Wextra -Wshadow -Wno-unused-parameter -Werror)

add_library(locar_core STATIC ${LOCAR_CORE_SOURCES})
target_include_directories(locar_core PUBLIC ${LOCAR_CORE_INCLUDE})
target_compile_options(locar_core PRIVATE ${LOCAR_WARNINGS} -O1)
target_compile_definitions(locar_core PUBLIC LOCAR_PLATFORM_NAME="host")
target_link_libraries(locar_core PUBLIC m)

# The same core with AddressSanitizer + UndefinedBehaviorSanitizer, for the fuzz test.
add_library(locar_core_san STATIC ${LOCAR_CORE_SOURCES})
target_include_directories(locar_core_san PUBLIC ${LOCAR_CORE_INCLUDE})
target_compile_options(locar_core_san PUBLIC ${LOCAR_WARNINGS} -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all)
target_link_options(locar_core_san PUBLIC -fsanitize=address,undefined)
target_compile_definitions(locar_core_san PUBLIC LOCAR_PLATFORM_NAME="host")
target_link_libraries(locar_core_san PUBLIC m)

add_subdirectory(ports/host)

enable_testing()
add_subdirectory(tests)
