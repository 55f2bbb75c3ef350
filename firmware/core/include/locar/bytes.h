/* Little-endian field access: every wire format in the firmware is little-endian and packed. */
#ifndef LOCAR_BYTES_H
#define LOCAR_BYTES_H
#include <stdint.h>

static inline void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static inline void put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}
static inline void put_u40(uint8_t *p, uint64_t v)
{
    for (int i = 0; i < 5; i++) p[i] = (uint8_t)(v >> (8 * i));
}
static inline uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static inline uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static inline uint64_t get_u40(const uint8_t *p)
{
    uint64_t v = 0;
    for (int i = 4; i >= 0; i--) v = (v << 8) | p[i];
    return v;
}
#endif
