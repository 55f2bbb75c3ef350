#include "locar/twr.h"

#include <string.h>

#include "locar/bytes.h"
#include "locar/crc.h"

static size_t payload_size(const twr_msg_t *m)
{
    switch (m->function) {
    case TWR_FC_POLL: return 1;
    case TWR_FC_RESPONSE: return m->has_times ? 10 : 0;
    case TWR_FC_FINAL: return 15;
    case TWR_FC_REPORT: return 4;
    default: return 0;
    }
}

size_t twr_encode(const twr_msg_t *m, uint8_t *buf, size_t cap)
{
    size_t n = payload_size(m);
    size_t total = TWR_HEADER_SIZE + n + 2;
    if (cap < total) return 0;
    buf[0] = 0x41;
    buf[1] = 0x88;
    buf[2] = m->seq;
    put_u16(buf + 3, m->panid);
    put_u16(buf + 5, m->dst);
    put_u16(buf + 7, m->src);
    buf[9] = m->function;
    uint8_t *p = buf + TWR_HEADER_SIZE;
    switch (m->function) {
    case TWR_FC_POLL: p[0] = m->mode; break;
    case TWR_FC_RESPONSE:
        if (m->has_times) {
            put_u40(p, m->t1);
            put_u40(p + 5, m->t2);
        }
        break;
    case TWR_FC_FINAL:
        put_u40(p, m->t1);
        put_u40(p + 5, m->t2);
        put_u40(p + 10, m->t3);
        break;
    case TWR_FC_REPORT: put_u32(p, (uint32_t)m->distance_mm); break;
    default: return 0;
    }
    put_u16(buf + TWR_HEADER_SIZE + n, crc16_kermit(buf, TWR_HEADER_SIZE + n));
    return total;
}

twr_decode_status_t twr_decode(const uint8_t *buf, size_t len, twr_msg_t *m)
{
    memset(m, 0, sizeof *m);
    if (len < TWR_HEADER_SIZE + 2) return TWR_DECODE_SHORT;
    if (get_u16(buf + len - 2) != crc16_kermit(buf, len - 2)) return TWR_DECODE_FCS;
    if (buf[0] != 0x41 || buf[1] != 0x88) return TWR_DECODE_NOT_DATA;
    m->seq = buf[2];
    m->panid = get_u16(buf + 3);
    m->dst = get_u16(buf + 5);
    m->src = get_u16(buf + 7);
    m->function = buf[9];
    const uint8_t *p = buf + TWR_HEADER_SIZE;
    size_t n = len - TWR_HEADER_SIZE - 2;
    switch (m->function) {
    case TWR_FC_POLL:
        if (n != 1) return TWR_DECODE_LENGTH;
        m->mode = p[0];
        break;
    case TWR_FC_RESPONSE:
        if (n == 10) {
            m->has_times = true;
            m->t1 = get_u40(p);
            m->t2 = get_u40(p + 5);
        } else if (n != 0) {
            return TWR_DECODE_LENGTH;
        }
        break;
    case TWR_FC_FINAL:
        if (n != 15) return TWR_DECODE_LENGTH;
        m->t1 = get_u40(p);
        m->t2 = get_u40(p + 5);
        m->t3 = get_u40(p + 10);
        break;
    case TWR_FC_REPORT:
        if (n != 4) return TWR_DECODE_LENGTH;
        m->distance_mm = (int32_t)get_u32(p);
        break;
    default: return TWR_DECODE_FUNCTION;
    }
    return TWR_DECODE_OK;
}

static twr_result_t to_mm(double tof_ticks, int32_t *distance_mm)
{
    double mm = tof_ticks * DW_TIME_UNIT_S * SPEED_OF_LIGHT_AIR * 1000.0;
    if (mm < TWR_MIN_RANGE_MM || mm > TWR_MAX_RANGE_MM) return TWR_ERR_RANGE;
    *distance_mm = (int32_t)(mm >= 0 ? mm + 0.5 : mm - 0.5);
    return TWR_OK;
}

twr_result_t twr_ds_distance(const twr_ds_times_t *t, int32_t *distance_mm)
{
    uint64_t ra = dw_sub(t->resp_rx, t->poll_tx);
    uint64_t da = dw_sub(t->final_tx, t->resp_rx);
    uint64_t rb = dw_sub(t->final_rx, t->resp_tx);
    uint64_t db = dw_sub(t->resp_tx, t->poll_rx);
    if (ra > TWR_MAX_INTERVAL_TICKS || da > TWR_MAX_INTERVAL_TICKS || rb > TWR_MAX_INTERVAL_TICKS ||
        db > TWR_MAX_INTERVAL_TICKS)
        return TWR_ERR_INTERVAL;
    /* A round trip can look shorter than the reply inside it, measured on the other clock, only
     * through antenna-delay over-compensation at very short range (allowed down to -5 m) and the
     * crystal offset between the two clocks (allowed up to 100 ppm of the reply time, 2.5x what
     * 802.15.4 permits). Anything beyond that is not a real exchange. */
    const int64_t base = (int64_t)(2.0 * 5.0 / SPEED_OF_LIGHT_AIR / DW_TIME_UNIT_S) + 1;
    if ((int64_t)ra - (int64_t)db < -(base + (int64_t)(db / 10000u)) ||
        (int64_t)rb - (int64_t)da < -(base + (int64_t)(da / 10000u)))
        return TWR_ERR_IMPOSSIBLE;
    int64_t num = (int64_t)ra * (int64_t)rb - (int64_t)da * (int64_t)db;
    int64_t den = (int64_t)(ra + rb + da + db);
    if (den <= 0) return TWR_ERR_IMPOSSIBLE;
    return to_mm((double)num / (double)den, distance_mm);
}

twr_result_t twr_ss_distance(uint64_t poll_tx, uint64_t resp_rx, uint64_t poll_rx, uint64_t resp_tx,
                             int32_t *distance_mm)
{
    uint64_t ra = dw_sub(resp_rx, poll_tx);
    uint64_t db = dw_sub(resp_tx, poll_rx);
    if (ra > TWR_MAX_INTERVAL_TICKS || db > TWR_MAX_INTERVAL_TICKS) return TWR_ERR_INTERVAL;
    return to_mm(((double)(int64_t)ra - (double)(int64_t)db) / 2.0, distance_mm);
}

const char *twr_result_name(twr_result_t r)
{
    switch (r) {
    case TWR_OK: return "ok";
    case TWR_ERR_INTERVAL: return "interval";
    case TWR_ERR_IMPOSSIBLE: return "impossible";
    case TWR_ERR_RANGE: return "out-of-range";
    }
    return "unknown";
}
