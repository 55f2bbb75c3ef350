# nRF52832 image for the DWM1001 (MDEK1001 boards). Configure with the ARM toolchain file:
#   cmake -S firmware/ports/nrf52832 -B build/nrf52832 -DCMAKE_TOOLCHAIN_FILE=firmware/ports/nrf52832/toolchain-arm-none-eabi.cmake
#   cmake --build build/nrf52832   -> locar-nrf52832.elf / .hex / .bin and a size report
cmake_minimum_required(VERSION 3.16)
project(locar_nrf52832 C)
set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE MinSizeRel)
endif()

include(${CMAKE_CURRENT_SOURCE_DIR}/../../core/sources.cmake)
set(PORT_SOURCES startup.c board.c dw1000.c ble_radio.c main.c)
add_executable(locar-nrf52832.elf ${LOCAR_CORE_SOURCES} ${PORT_SOURCES})
target_include_directories(locar-nrf52832.elf PRIVATE ${LOCAR_CORE_INCLUDE} ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(locar-nrf52832.elf PRIVATE LOCAR_PLATFORM_NAME="nrf52832")
target_compile_options(locar-nrf52832.elf PRIVATE -Wall -Wextra -Wshadow -Wno-unused-parameter -Werror
                       -ffunction-sections -fdata-sections -fno-common)
target_link_options(locar-nrf52832.elf PRIVATE -T${CMAKE_CURRENT_SOURCE_DIR}/nrf52832.ld -nostartfiles
                    --specs=nano.specs -Wl,--gc-sections -Wl,-Map=locar-nrf52832.map -Wl,--print-memory-usage)
target_link_libraries(locar-nrf52832.elf PRIVATE m)
set_target_properties(locar-nrf52832.elf PROPERTIES LINK_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/nrf52832.ld)

add_custom_command(TARGET locar-nrf52832.elf POST_BUILD
  COMMAND ${CMAKE_OBJCOPY} -O ihex locar-nrf52832.elf locar-nrf52832.hex
  COMMAND ${CMAKE_OBJCOPY} -O binary locar-nrf52832.elf locar-nrf52832.bin
  COMMAND ${CMAKE_SIZE} -A -d locar-nrf52832.elf
  COMMAND ${CMAKE_SIZE} locar-nrf52832.elf
  COMMENT "nRF52832 image: hex/bin and size report")
