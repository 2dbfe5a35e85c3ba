/* Little-endian fields of the protocol's payloads (docs/protocol.md: all multi-byte fields
 * little-endian, f32/f64 IEEE 754), without the C library. */
#ifndef GIMBAL_LE_H
#define GIMBAL_LE_H

#include <stdbool.h>
#include <stdint.h>

static inline void le_put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static inline void le_put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}

static inline uint16_t le_get16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
}

static inline uint32_t le_get32(const uint8_t *p)
{
    uint32_t v = 0;
    for (int i = 3; i >= 0; i--) v = (v << 8) | p[i];
    return v;
}

static inline uint64_t le_get64(const uint8_t *p)
{
    uint64_t v = 0;
    for (int i = 7; i >= 0; i--) v = (v << 8) | p[i];
    return v;
}

/* the bits of a float and back (a union is the C11 way to type-pun) */
static inline uint32_t f32_bits(float f)
{
    union { float f; uint32_t u; } x = {.f = f};
    return x.u;
}

static inline float f32_from_bits(uint32_t u)
{
    union { uint32_t u; float f; } x = {.u = u};
    return x.f;
}

static inline double f64_from_bits(uint64_t u)
{
    union { uint64_t u; double d; } x = {.u = u};
    return x.d;
}

static inline void le_put_f32(uint8_t *p, float f) { le_put32(p, f32_bits(f)); }
static inline float le_get_f32(const uint8_t *p) { return f32_from_bits(le_get32(p)); }

/* NaN and infinities have all exponent bits set */
static inline bool f32_finite(float f) { return ((f32_bits(f) >> 23) & 0xFFu) != 0xFFu; }
static inline bool f64_bits_finite(uint64_t u) { return ((u >> 52) & 0x7FFu) != 0x7FFu; }

#endif
