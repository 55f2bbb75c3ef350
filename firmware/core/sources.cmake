# Portable core sources, shared by the host build and the nRF52832 image.
set(LOCAR_CORE_DIR ${CMAKE_CURRENT_LIST_DIR})
set(LOCAR_CORE_SOURCES
    ${LOCAR_CORE_DIR}/src/advert.c
    ${LOCAR_CORE_DIR}/src/at.c
    ${LOCAR_CORE_DIR}/src/crc.c
    ${LOCAR_CORE_DIR}/src/neighbors.c
    ${LOCAR_CORE_DIR}/src/node.c
    ${LOCAR_CORE_DIR}/src/node_commands.c
    ${LOCAR_CORE_DIR}/src/pbenc.c
    ${LOCAR_CORE_DIR}/src/power.c
    ${LOCAR_CORE_DIR}/src/report.c
    ${LOCAR_CORE_DIR}/src/sched.c
    ${LOCAR_CORE_DIR}/src/settings.c
    ${LOCAR_CORE_DIR}/src/tuwb_table.c
    ${LOCAR_CORE_DIR}/src/twr.c)
set(LOCAR_CORE_INCLUDE ${LOCAR_CORE_DIR}/include)
