#include "locar/pbenc.h"

#include <stdbool.h>
#include <string.h>

typedef struct {
    uint8_t *buf;
    size_t cap, len;
    bool overflow;
} pbw_t;

static void put(pbw_t *w, uint8_t b)
{
    if (w->len < w->cap) w->buf[w->len++] = b;
    else w->overflow = true;
}

static void varint(pbw_t *w, uint64_t v)
{
    do {
        uint8_t b = (uint8_t)(v & 0x7F);
        v >>= 7;
        put(w, v ? (uint8_t)(b | 0x80) : b);
    } while (v);
}

static size_t varint_size(uint64_t v)
{
    size_t n = 1;
    while (v >>= 7) n++;
    return n;
}

static void key(pbw_t *w, unsigned field, unsigned wire) { varint(w, ((uint64_t)field << 3) | wire); }

static void string_field(pbw_t *w, unsigned field, const char *s)
{
    size_t n = strlen(s);
    if (!n) return; /* proto3 default */
    key(w, field, 2);
    varint(w, n);
    for (size_t i = 0; i < n; i++) put(w, (uint8_t)s[i]);
}

static void double_field(pbw_t *w, unsigned field, double v, bool always)
{
    if (!always && v == 0.0) return;
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits); /* IEEE 754 binary64; both targets are little-endian */
    key(w, field, 1);
    for (int i = 0; i < 8; i++) put(w, (uint8_t)(bits >> (8 * i)));
}

static void id_text(char *out, uint16_t id)
{
    char tmp[6];
    int n = 0;
    do {
        tmp[n++] = (char)('0' + id % 10);
        id /= 10;
    } while (id);
    for (int i = 0; i < n; i++) out[i] = tmp[n - 1 - i];
    out[n] = '\0';
}

static size_t range_sample(uint16_t self, const range_entry_t *e, uint8_t *out, size_t cap)
{
    pbw_t w = {out, cap, 0, false};
    char a[6], b[6];
    bool initiator = (e->flags & RANGE_FLAG_INITIATOR) != 0;
    id_text(a, initiator ? self : e->peer);
    id_text(b, initiator ? e->peer : self);
    string_field(&w, 1, a);
    string_field(&w, 2, b);
    double_field(&w, 3, e->t_ms / 1000.0, false);
    double_field(&w, 4, e->range_mm / 1000.0, false);
    if (e->rssi != -128) double_field(&w, 5, (double)e->rssi, true); /* optional: present when known */
    return w.overflow ? 0 : w.len;
}

size_t pb_range_envelope(uint16_t self, uint64_t sequence, uint32_t report_ms, const range_entry_t *e,
                         uint8_t *out, size_t cap)
{
    uint8_t inner[64];
    size_t n = range_sample(self, e, inner, sizeof inner);
    if (!n) return 0;
    pbw_t w = {out, cap, 0, false};
    char s[6];
    id_text(s, self);
    string_field(&w, 2, s);
    if (sequence) {
        key(&w, 3, 0);
        varint(&w, sequence);
    }
    double_field(&w, 4, report_ms / 1000.0, false);
    key(&w, 11, 2);
    varint(&w, n);
    for (size_t i = 0; i < n; i++) put(&w, inner[i]);
    return w.overflow ? 0 : w.len;
}

size_t pb_range_record(uint16_t self, uint64_t sequence, uint32_t report_ms, const range_entry_t *e, uint8_t *out,
                       size_t cap)
{
    uint8_t env[96];
    size_t n = pb_range_envelope(self, sequence, report_ms, e, env, sizeof env);
    if (!n || cap < varint_size(n) + n) return 0;
    pbw_t w = {out, cap, 0, false};
    varint(&w, n);
    for (size_t i = 0; i < n; i++) put(&w, env[i]);
    return w.overflow ? 0 : w.len;
}
