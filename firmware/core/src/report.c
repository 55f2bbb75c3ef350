#include "locar/report.h"

#include <string.h>

#include "locar/bytes.h"
#include "locar/crc.h"
#include "locar/hal.h"
#include "locar/settings.h"

size_t frame_encode(uint8_t type, const uint8_t *payload, size_t len, uint8_t *out, size_t cap)
{
    if (len > FRAME_MAX_PAYLOAD || cap < len + FRAME_OVERHEAD) return 0;
    out[0] = FRAME_MAGIC;
    out[1] = REPORT_VERSION;
    out[2] = type;
    put_u16(out + 3, (uint16_t)len);
    if (len) memcpy(out + 5, payload, len);
    put_u16(out + 5 + len, crc16_ccitt(out + 1, 4 + len));
    return len + FRAME_OVERHEAD;
}

void frame_decoder_init(frame_decoder_t *d) { memset(d, 0, sizeof *d); }

bool frame_decoder_feed(frame_decoder_t *d, uint8_t byte, frame_t *out)
{
    if (d->len == 0 && byte != FRAME_MAGIC) {
        d->resyncs++;
        return false;
    }
    d->buf[d->len++] = byte;
    if (d->len == 2 && byte != REPORT_VERSION) {
        d->len = 0;
        d->resyncs++;
        return false;
    }
    if (d->len < 5) return false;
    uint16_t n = get_u16(d->buf + 3);
    if (n > FRAME_MAX_PAYLOAD) {
        d->len = 0;
        d->resyncs++;
        return false;
    }
    if (d->len < (size_t)n + FRAME_OVERHEAD) return false;
    d->len = 0;
    if (get_u16(d->buf + 5 + n) != crc16_ccitt(d->buf + 1, 4u + n)) {
        d->crc_errors++;
        return false;
    }
    out->type = d->buf[2];
    out->len = n;
    out->payload = d->buf + 5;
    return true;
}

/* RANGE payload: u16 self id, u32 t_ms (report time), u8 count, then count x 12-byte entries:
 * u16 peer, i32 range_mm, i8 rssi_dbm, u8 flags, u32 t_ms (measurement time) */
size_t payload_range(uint16_t self, uint32_t t_ms, const range_entry_t *e, size_t n, uint8_t *out, size_t cap)
{
    if (cap < 7 + 12 * n || n > 255) return 0;
    put_u16(out, self);
    put_u32(out + 2, t_ms);
    out[6] = (uint8_t)n;
    uint8_t *p = out + 7;
    for (size_t i = 0; i < n; i++, p += 12) {
        put_u16(p, e[i].peer);
        put_u32(p + 2, (uint32_t)e[i].range_mm);
        p[6] = (uint8_t)e[i].rssi;
        p[7] = e[i].flags;
        put_u32(p + 8, e[i].t_ms);
    }
    return 7 + 12 * n;
}

/* BOOT payload (12 bytes): u16 id, u8 fw major, minor, patch, u8 reset reason, u8 settings status,
 * u8 report version, u32 t_ms */
size_t payload_boot(const boot_info_t *b, uint8_t *out, size_t cap)
{
    if (cap < 12) return 0;
    put_u16(out, b->id);
    out[2] = b->fw_major;
    out[3] = b->fw_minor;
    out[4] = b->fw_patch;
    out[5] = b->reset_reason;
    out[6] = b->settings_status;
    out[7] = REPORT_VERSION;
    put_u32(out + 8, b->t_ms);
    return 12;
}

/* DROP payload (7 bytes): u32 t_ms, u16 peer, u8 reason */
size_t payload_drop(uint32_t t_ms, uint16_t peer, uint8_t reason, uint8_t *out, size_t cap)
{
    if (cap < 7) return 0;
    put_u32(out, t_ms);
    put_u16(out + 4, peer);
    out[6] = reason;
    return 7;
}

/* ERROR payload: u32 t_ms, u8 code, then the message text (not NUL-terminated) */
size_t payload_error(uint32_t t_ms, uint8_t code, const char *text, uint8_t *out, size_t cap)
{
    size_t n = strlen(text);
    if (cap < 5) return 0;
    if (n > cap - 5) n = cap - 5;
    put_u32(out, t_ms);
    out[4] = code;
    memcpy(out + 5, text, n);
    return 5 + n;
}

/* metres with 3 decimals without floating-point printf (newlib-nano leaves it out) */
static void fmt_metres(char *buf, size_t cap, int32_t mm)
{
    textbuf_t tb;
    textbuf_init(&tb, buf, cap);
    long v = mm;
    const char *sign = "";
    if (v < 0) {
        sign = "-";
        v = -v;
    }
    textbuf_printf(&tb, "%s%ld.%03ld", sign, v / 1000, v % 1000);
}

void text_range(textbuf_t *tb, bool json, uint16_t self, const range_entry_t *e)
{
    char m[16];
    fmt_metres(m, sizeof m, e->range_mm);
    char role = (e->flags & RANGE_FLAG_INITIATOR) ? 'I' : 'R';
    if (json)
        textbuf_printf(tb,
                       "{\"v\":%d,\"type\":\"range\",\"t_ms\":%lu,\"self\":%u,\"peer\":%u,\"range_m\":%s,"
                       "\"rssi\":%d,\"role\":\"%c\"}\r\n",
                       REPORT_VERSION, (unsigned long)e->t_ms, self, e->peer, m, e->rssi, role);
    else
        textbuf_printf(tb, "+RANGE:%d,%lu,%u,%u,%s,%d,%c\r\n", REPORT_VERSION, (unsigned long)e->t_ms, self,
                       e->peer, m, e->rssi, role);
}

void text_boot(textbuf_t *tb, bool json, const boot_info_t *b)
{
    const char *st = settings_status_name((settings_status_t)b->settings_status);
    if (json)
        textbuf_printf(tb,
                       "{\"v\":%d,\"type\":\"boot\",\"t_ms\":%lu,\"id\":%u,\"fw\":\"%u.%u.%u\",\"reset\":\"%s\","
                       "\"settings\":\"%s\"}\r\n",
                       REPORT_VERSION, (unsigned long)b->t_ms, b->id, b->fw_major, b->fw_minor, b->fw_patch,
                       reset_reason_name(b->reset_reason), st);
    else
        textbuf_printf(tb, "+BOOT:%d,%lu,%u,%u.%u.%u,%s,%s\r\n", REPORT_VERSION, (unsigned long)b->t_ms, b->id,
                       b->fw_major, b->fw_minor, b->fw_patch, reset_reason_name(b->reset_reason), st);
}

void text_drop(textbuf_t *tb, bool json, uint32_t t_ms, uint16_t peer, uint8_t reason)
{
    if (json)
        textbuf_printf(tb, "{\"v\":%d,\"type\":\"drop\",\"t_ms\":%lu,\"peer\":%u,\"reason\":\"%s\"}\r\n",
                       REPORT_VERSION, (unsigned long)t_ms, peer, drop_reason_name(reason));
    else
        textbuf_printf(tb, "+DROP:%d,%lu,%u,%s\r\n", REPORT_VERSION, (unsigned long)t_ms, peer,
                       drop_reason_name(reason));
}

void text_error(textbuf_t *tb, bool json, uint32_t t_ms, uint8_t code, const char *text)
{
    if (json)
        textbuf_printf(tb, "{\"v\":%d,\"type\":\"error\",\"t_ms\":%lu,\"code\":%u,\"text\":\"%s\"}\r\n",
                       REPORT_VERSION, (unsigned long)t_ms, code, text);
    else
        textbuf_printf(tb, "+ERROR:%d,%lu,%u,%s\r\n", REPORT_VERSION, (unsigned long)t_ms, code, text);
}

const char *reset_reason_name(uint8_t reason)
{
    switch (reason) {
    case RESET_POWER_ON: return "power-on";
    case RESET_SOFTWARE: return "software";
    case RESET_WATCHDOG: return "watchdog";
    case RESET_PIN: return "pin";
    case RESET_LOCKUP: return "lockup";
    default: return "other";
    }
}

const char *drop_reason_name(uint8_t reason) { return reason == DROP_EVICTED ? "evicted" : "timeout"; }
