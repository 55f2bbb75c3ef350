/* The node application: discovery, power states, ranging exchanges, reports and the AT commands. */
#include "locar/node.h"

#include <string.h>

#include "locar/advert.h"
#include "locar/pbenc.h"

#ifndef LOCAR_PLATFORM_NAME
#define LOCAR_PLATFORM_NAME "unknown"
#endif
#define REPLY_DELAY_TICKS ((uint64_t)(TWR_REPLY_DELAY_US * DW_TICKS_PER_US))
#define DISTANCE_REJECTED INT32_MIN

static uint32_t now_ms(const locar_node_t *n) { return (uint32_t)(n->hal->now_us(n->hal->ctx) / 1000u); }
static uint64_t now_us(const locar_node_t *n) { return n->hal->now_us(n->hal->ctx); }
static settings_t *cfg(locar_node_t *n) { return &n->store.values; }

/* ---------------------------------------------------------------- output */

static void emit_frame(locar_node_t *n, uint8_t type, const uint8_t *payload, size_t len)
{
    size_t total = frame_encode(type, payload, len, n->out, sizeof n->out);
    if (total) n->hal->uart_write(n->hal->ctx, n->out, total);
}

static void emit_text(locar_node_t *n, const char *text, size_t len)
{
    n->hal->uart_write(n->hal->ctx, (const uint8_t *)text, len);
}

static bool binary(locar_node_t *n) { return cfg(n)->format >= FORMAT_BINARY; }
static bool json(locar_node_t *n) { return cfg(n)->format == FORMAT_JSON; }

static void emit_error(locar_node_t *n, uint8_t code, const char *text)
{
    if (binary(n)) {
        uint8_t p[96];
        size_t len = payload_error(now_ms(n), code, text, p, sizeof p);
        emit_frame(n, FRAME_ERROR, p, len);
    } else {
        char buf[160];
        textbuf_t tb;
        textbuf_init(&tb, buf, sizeof buf);
        text_error(&tb, json(n), now_ms(n), code, text);
        emit_text(n, buf, tb.len);
    }
}

/* A rejected TWR result as an asynchronous error, at most one per second (a badly wrong antenna delay
 * would otherwise flood the UART). */
static void report_rejected(locar_node_t *n, uint16_t peer, twr_result_t r)
{
    n->stats.rejected++;
    uint32_t t = now_ms(n);
    if (n->last_reject_report_ms && t - n->last_reject_report_ms < 1000u) return;
    n->last_reject_report_ms = t ? t : 1;
    char text[64];
    textbuf_t tb;
    textbuf_init(&tb, text, sizeof text);
    textbuf_printf(&tb, "twr result with %u rejected: %s", peer, twr_result_name(r));
    emit_error(n, ERR_TWR_REJECTED, text);
}

static void emit_drop(locar_node_t *n, uint16_t peer, uint8_t reason)
{
    if (binary(n)) {
        uint8_t p[8];
        size_t len = payload_drop(now_ms(n), peer, reason, p, sizeof p);
        emit_frame(n, FRAME_DROP, p, len);
    } else {
        char buf[96];
        textbuf_t tb;
        textbuf_init(&tb, buf, sizeof buf);
        text_drop(&tb, json(n), now_ms(n), peer, reason);
        emit_text(n, buf, tb.len);
    }
}

static void emit_boot(locar_node_t *n)
{
    boot_info_t b = {.id = cfg(n)->id,
                     .fw_major = FW_VERSION_MAJOR,
                     .fw_minor = FW_VERSION_MINOR,
                     .fw_patch = FW_VERSION_PATCH,
                     .reset_reason = (uint8_t)n->reset_reason,
                     .settings_status = (uint8_t)n->store.status,
                     .t_ms = now_ms(n)};
    if (binary(n)) {
        uint8_t p[12];
        size_t len = payload_boot(&b, p, sizeof p);
        emit_frame(n, FRAME_BOOT, p, len);
    } else {
        char buf[160];
        textbuf_t tb;
        textbuf_init(&tb, buf, sizeof buf);
        text_boot(&tb, json(n), &b);
        emit_text(n, buf, tb.len);
    }
}

static void emit_ranges(locar_node_t *n, const range_entry_t *e, size_t count)
{
    if (count == 0) return;
    if (cfg(n)->format == FORMAT_PROTOBUF) {
        uint8_t p[FRAME_MAX_PAYLOAD];
        size_t len = 0;
        for (size_t i = 0; i < count; i++) {
            uint8_t rec[112];
            size_t k = pb_range_record(cfg(n)->id, ++n->pb_sequence, now_ms(n), &e[i], rec, sizeof rec);
            if (len + k > sizeof p) { /* frame full: send it and start the next */
                emit_frame(n, FRAME_RANGE_PB, p, len);
                len = 0;
            }
            memcpy(p + len, rec, k);
            len += k;
        }
        emit_frame(n, FRAME_RANGE_PB, p, len);
        return;
    }
    if (binary(n)) {
        uint8_t p[7 + 12 * NT_CAPACITY];
        size_t len = payload_range(cfg(n)->id, now_ms(n), e, count, p, sizeof p);
        emit_frame(n, FRAME_RANGE, p, len);
        return;
    }
    for (size_t i = 0; i < count; i++) {
        char buf[160];
        textbuf_t tb;
        textbuf_init(&tb, buf, sizeof buf);
        text_range(&tb, json(n), cfg(n)->id, &e[i]);
        emit_text(n, buf, tb.len);
    }
}

static void flush_reports(locar_node_t *n)
{
    if (!n->any_update) return;
    if (cfg(n)->streammode == 1) {
        emit_ranges(n, n->pending, n->npending);
    } else {
        range_entry_t all[NT_CAPACITY];
        size_t count = 0;
        for (uint8_t i = 0; i < n->nt.count; i++) {
            const neighbor_t *nb = &n->nt.entries[i];
            if (nb->range_mm == NT_NO_RANGE) continue;
            all[count++] = (range_entry_t){.peer = nb->id,
                                           .range_mm = nb->range_mm,
                                           .rssi = nb->rssi,
                                           .flags = RANGE_FLAG_DSTWR * (cfg(n)->twrmode == 1),
                                           .t_ms = nb->range_ms};
        }
        emit_ranges(n, all, count);
    }
    for (uint8_t i = 0; i < n->nt.count; i++) n->nt.entries[i].updated = false;
    n->npending = 0;
    n->any_update = false;
}

static void record_range(locar_node_t *n, uint16_t peer, int32_t mm, bool initiator)
{
    neighbor_t *nb = nt_find(&n->nt, peer);
    uint32_t t = now_ms(n);
    int8_t rssi = -128;
    if (nb) {
        nb->range_mm = mm;
        nb->range_ms = t;
        nb->ranges_ok++;
        nb->updated = true;
        rssi = nb->rssi;
    }
    uint8_t mode = initiator ? n->ini.mode : n->rsp.mode;
    range_entry_t e = {.peer = peer,
                       .range_mm = mm,
                       .rssi = rssi,
                       .flags = (uint8_t)((initiator ? RANGE_FLAG_INITIATOR : 0) | (mode ? RANGE_FLAG_DSTWR : 0)),
                       .t_ms = t};
    /* every range is reported (no coalescing per peer): the queue is flushed on the report tick or
     * when it fills up */
    if (n->npending >= NT_CAPACITY) flush_reports(n);
    n->pending[n->npending++] = e;
    n->any_update = true;
    if (initiator) n->stats.ranges_initiator++;
    else n->stats.ranges_responder++;
    if (cfg(n)->ledmode == 2) n->hal->led_set(n->hal->ctx, 1, (n->stats.ranges_initiator + n->stats.ranges_responder) & 1);
}

/* ---------------------------------------------------------------- radios and power states */

static void update_advert(locar_node_t *n)
{
    if (n->power.state == PWR_OFF) {
        if (n->adv_valid) n->hal->ble_advertise(n->hal->ctx, NULL, 0, 0);
        n->adv_valid = false;
        return;
    }
    advert_t a = {.id = cfg(n)->id, .flags = 0, .panid = cfg(n)->panid};
    if (n->uwb_wish) a.flags |= ADV_FLAG_WANTS_RANGING;
    if (n->uwb_powered) a.flags |= ADV_FLAG_UWB_ON;
    if (cfg(n)->rate_ms == 0) a.flags |= ADV_FLAG_LISTEN_ONLY;
    uint8_t payload[ADV_PAYLOAD_LEN];
    size_t len = advert_build(&a, payload, sizeof payload);
    /* re-programming an unchanged advertisement would reset its timing on some ports */
    if (n->adv_valid && memcmp(payload, n->adv_last, len) == 0) return;
    memcpy(n->adv_last, payload, len);
    n->adv_valid = true;
    n->hal->ble_advertise(n->hal->ctx, payload, len, BLE_ADV_INTERVAL_MS);
}

static void set_scan(locar_node_t *n, bool on)
{
    if (n->scanning == on) return;
    n->scanning = on;
    n->hal->ble_scan(n->hal->ctx, on);
}

uint32_t locar_node_period_ms(const locar_node_t *n)
{
    uint16_t r = n->store.values.rate_ms;
    if (r != RATE_AUTO) return r;
    return tuwb_lookup((uint8_t)(n->nt.count + 1))->t_uwb_ms;
}

static void abort_exchanges(locar_node_t *n)
{
    memset(&n->ini, 0, sizeof n->ini);
    memset(&n->rsp, 0, sizeof n->rsp);
    n->tx_pending = TX_NONE;
    n->hal->timer_stop(n->hal->ctx, TIMER_TWR_TIMEOUT);
    n->hal->timer_stop(n->hal->ctx, TIMER_RESP_TIMEOUT);
}

static void uwb_apply(locar_node_t *n, bool on)
{
    if (on && !n->uwb_powered) {
        uwb_config_t c = {.channel = cfg(n)->channel,
                          .txpower = cfg(n)->txpower,
                          .panid = cfg(n)->panid,
                          .short_addr = cfg(n)->id};
        if (!n->hal->uwb_power(n->hal->ctx, true, &c)) {
            emit_error(n, ERR_UWB, "uwb radio did not start");
            return;
        }
        n->uwb_powered = true;
        n->hal->uwb_rx_enable(n->hal->ctx, true);
    } else if (!on && n->uwb_powered) {
        abort_exchanges(n);
        n->hal->uwb_rx_enable(n->hal->ctx, false);
        n->hal->uwb_power(n->hal->ctx, false, NULL);
        n->uwb_powered = false;
    }
}

static void arm_poll(locar_node_t *n, uint32_t delay_us)
{
    n->polling = true;
    n->hal->timer_start(n->hal->ctx, TIMER_POLL, delay_us);
}

static void stop_polling(locar_node_t *n)
{
    n->polling = false;
    n->hal->timer_stop(n->hal->ctx, TIMER_POLL);
}

static void update_leds(locar_node_t *n)
{
    bool on = cfg(n)->ledmode != 0;
    n->hal->led_set(n->hal->ctx, 0, on && n->power.state != PWR_OFF);
    if (cfg(n)->ledmode != 2) n->hal->led_set(n->hal->ctx, 1, on && n->power.state == PWR_ACTIVE);
}

/* Brings radios, scanning and timers in line with the wanted power state. */
static void apply_state(locar_node_t *n)
{
    bool woken = (int32_t)(n->wake_until_ms - now_ms(n)) > 0;
    pwr_state_t want = power_decide(n->ble_on, n->uwb_wish, woken);
    bool changed = power_set(&n->power, want, now_us(n));
    switch (want) {
    case PWR_OFF:
        uwb_apply(n, false);
        set_scan(n, false);
        n->hal->timer_stop(n->hal->ctx, TIMER_SCAN);
        stop_polling(n);
        break;
    case PWR_IDLE:
        uwb_apply(n, false);
        stop_polling(n);
        if (changed) { /* start the scan duty cycle with a window */
            set_scan(n, true);
            n->hal->timer_start(n->hal->ctx, TIMER_SCAN, IDLE_SCAN_WINDOW_MS * 1000u);
        }
        break;
    case PWR_ACTIVE:
        uwb_apply(n, true);
        n->hal->timer_stop(n->hal->ctx, TIMER_SCAN);
        set_scan(n, true);
        /* also when already ACTIVE (woken by a neighbour) and the wish comes now */
        if (!n->polling && n->uwb_wish && cfg(n)->rate_ms != 0)
            arm_poll(n, n->hal->rng(n->hal->ctx) % (locar_node_period_ms(n) * 1000u + 1u));
        break;
    }
    update_advert(n);
    update_leds(n);
}

/* ---------------------------------------------------------------- ranging */

static bool send_frame(locar_node_t *n, const twr_msg_t *m, uint64_t at, tx_kind_t kind)
{
    uint8_t frame[TWR_FRAME_MAX];
    size_t len = twr_encode(m, frame, sizeof frame);
    if (!len || !n->hal->uwb_tx(n->hal->ctx, frame, len, at)) {
        n->stats.tx_errors++;
        return false;
    }
    n->tx_pending = kind;
    return true;
}

static void initiator_finish(locar_node_t *n, bool success)
{
    uint16_t peer = n->ini.peer;
    memset(&n->ini, 0, sizeof n->ini);
    n->hal->timer_stop(n->hal->ctx, TIMER_TWR_TIMEOUT);
    sched_on_result(&n->sched, success);
    if (!success) {
        n->stats.failures++;
        neighbor_t *nb = nt_find(&n->nt, peer);
        if (nb) nb->ranges_failed++;
        /* back off from now: replaces the regular next-period timer */
        if (n->uwb_wish && cfg(n)->rate_ms != 0)
            arm_poll(n, sched_next_delay_us(&n->sched, locar_node_period_ms(n), n->hal->rng(n->hal->ctx)));
    }
}

static void responder_finish(locar_node_t *n)
{
    memset(&n->rsp, 0, sizeof n->rsp);
    n->hal->timer_stop(n->hal->ctx, TIMER_RESP_TIMEOUT);
}

static void start_poll(locar_node_t *n)
{
    uint32_t period = locar_node_period_ms(n);
    uint32_t rnd = n->hal->rng(n->hal->ctx);
    if (n->power.state != PWR_ACTIVE || !n->uwb_wish || period == 0) {
        n->polling = false; /* the wish is gone: the next STARTUWB re-arms */
        return;
    }
    if (n->ini.phase != TWR_IDLE || n->rsp.phase != TWR_IDLE ||
        now_us(n) - n->last_foreign_us < SCHED_BUSY_WINDOW_US) {
        /* channel busy (own exchange or overheard one): defer without counting a failure */
        n->sched.deferrals++;
        n->stats.deferrals++;
        arm_poll(n, sched_defer_us(rnd));
        return;
    }
    int idx = sched_pick(&n->sched, &n->nt);
    arm_poll(n, sched_next_delay_us(&n->sched, period, rnd));
    if (idx < 0) return;
    n->ini = (twr_session_t){.phase = TWR_I_POLL_SENT,
                             .peer = n->nt.entries[idx].id,
                             .seq = n->next_seq++,
                             .mode = cfg(n)->twrmode};
    twr_msg_t m = {.seq = n->ini.seq,
                   .panid = cfg(n)->panid,
                   .dst = n->ini.peer,
                   .src = cfg(n)->id,
                   .function = TWR_FC_POLL,
                   .mode = n->ini.mode};
    n->stats.polls++;
    if (!send_frame(n, &m, UWB_TX_NOW, TX_POLL)) {
        initiator_finish(n, false);
        return;
    }
    n->hal->timer_start(n->hal->ctx, TIMER_TWR_TIMEOUT, n->hal->twr_step_timeout_us);
}

static void on_poll(locar_node_t *n, const twr_msg_t *m, uint64_t raw_rx)
{
    if (n->ini.phase != TWR_IDLE || n->rsp.phase != TWR_IDLE) {
        n->stats.busy_ignored++; /* half duplex: the initiator will time out and back off */
        return;
    }
    uint16_t delay = cfg(n)->antenna_delay;
    uint64_t at = dw_add(raw_rx, REPLY_DELAY_TICKS) & DW_DELAYED_TX_MASK;
    n->rsp = (twr_session_t){.phase = TWR_R_RESP_SENT,
                             .peer = m->src,
                             .seq = m->seq,
                             .mode = m->mode ? 1 : 0,
                             .poll_rx = dw_rx_compensate(raw_rx, delay),
                             .resp_tx = dw_tx_compensate(at, delay)};
    twr_msg_t r = {.seq = m->seq, .panid = cfg(n)->panid, .dst = m->src, .src = cfg(n)->id,
                   .function = TWR_FC_RESPONSE};
    if (n->rsp.mode == 0) {
        r.has_times = true;
        r.t1 = n->rsp.poll_rx;
        r.t2 = n->rsp.resp_tx;
    }
    if (!send_frame(n, &r, at, TX_RESPONSE)) {
        responder_finish(n);
        return;
    }
    n->stats.responded++;
    n->hal->timer_start(n->hal->ctx, TIMER_RESP_TIMEOUT, 2u * n->hal->twr_step_timeout_us);
}

static void send_report(locar_node_t *n, uint16_t peer, uint8_t seq, int32_t mm)
{
    twr_msg_t rep = {.seq = seq, .panid = cfg(n)->panid, .dst = peer, .src = cfg(n)->id,
                     .function = TWR_FC_REPORT, .distance_mm = mm};
    send_frame(n, &rep, UWB_TX_NOW, TX_REPORT);
}

static void on_response(locar_node_t *n, const twr_msg_t *m, uint64_t raw_rx)
{
    if (n->ini.phase != TWR_I_POLL_SENT || !n->ini.tx_stamped || m->src != n->ini.peer || m->seq != n->ini.seq)
        return;
    uint16_t delay = cfg(n)->antenna_delay;
    n->ini.resp_rx = dw_rx_compensate(raw_rx, delay);
    if (n->ini.mode == 0) { /* SS-TWR: done after the response */
        int32_t mm = DISTANCE_REJECTED;
        twr_result_t r = m->has_times ? twr_ss_distance(n->ini.poll_tx, n->ini.resp_rx, m->t1, m->t2, &mm)
                                      : TWR_ERR_IMPOSSIBLE;
        uint16_t peer = n->ini.peer;
        uint8_t seq = n->ini.seq;
        if (r == TWR_OK) record_range(n, peer, mm, true);
        else {
            report_rejected(n, peer, r);
            mm = DISTANCE_REJECTED;
        }
        initiator_finish(n, r == TWR_OK);
        send_report(n, peer, seq, mm);
        return;
    }
    uint64_t at = dw_add(raw_rx, REPLY_DELAY_TICKS) & DW_DELAYED_TX_MASK;
    n->ini.final_tx = dw_tx_compensate(at, delay);
    twr_msg_t f = {.seq = n->ini.seq, .panid = cfg(n)->panid, .dst = n->ini.peer, .src = cfg(n)->id,
                   .function = TWR_FC_FINAL, .t1 = n->ini.poll_tx, .t2 = n->ini.resp_rx, .t3 = n->ini.final_tx};
    if (!send_frame(n, &f, at, TX_FINAL)) {
        initiator_finish(n, false);
        return;
    }
    n->ini.phase = TWR_I_FINAL_SENT;
    n->hal->timer_start(n->hal->ctx, TIMER_TWR_TIMEOUT, n->hal->twr_step_timeout_us + TWR_REPLY_DELAY_US);
}

static void on_final(locar_node_t *n, const twr_msg_t *m, uint64_t raw_rx)
{
    if (n->rsp.phase != TWR_R_RESP_SENT || !n->rsp.tx_stamped || m->src != n->rsp.peer || m->seq != n->rsp.seq ||
        n->rsp.mode != 1)
        return;
    twr_ds_times_t t = {.poll_tx = m->t1,
                        .resp_rx = m->t2,
                        .final_tx = m->t3,
                        .poll_rx = n->rsp.poll_rx,
                        .resp_tx = n->rsp.resp_tx,
                        .final_rx = dw_rx_compensate(raw_rx, cfg(n)->antenna_delay)};
    int32_t mm = DISTANCE_REJECTED;
    twr_result_t r = twr_ds_distance(&t, &mm);
    uint16_t peer = n->rsp.peer;
    uint8_t seq = n->rsp.seq;
    if (r == TWR_OK) record_range(n, peer, mm, false);
    else {
        report_rejected(n, peer, r);
        mm = DISTANCE_REJECTED;
    }
    responder_finish(n);
    send_report(n, peer, seq, mm);
}

static void on_report(locar_node_t *n, const twr_msg_t *m)
{
    if (n->ini.phase == TWR_I_FINAL_SENT && m->src == n->ini.peer && m->seq == n->ini.seq) {
        bool ok = m->distance_mm != DISTANCE_REJECTED && m->distance_mm >= TWR_MIN_RANGE_MM &&
                  m->distance_mm <= TWR_MAX_RANGE_MM;
        if (ok) record_range(n, m->src, m->distance_mm, true);
        initiator_finish(n, ok);
    } else if (n->rsp.phase == TWR_R_RESP_SENT && n->rsp.mode == 0 && m->src == n->rsp.peer &&
               m->seq == n->rsp.seq) {
        if (m->distance_mm != DISTANCE_REJECTED && m->distance_mm >= TWR_MIN_RANGE_MM &&
            m->distance_mm <= TWR_MAX_RANGE_MM)
            record_range(n, m->src, m->distance_mm, false);
        responder_finish(n);
    }
}

void locar_node_on_uwb_rx(locar_node_t *n, const uint8_t *frame, size_t len, uint64_t rx_time)
{
    if (!n->uwb_powered) return;
    twr_msg_t m;
    if (twr_decode(frame, len, &m) != TWR_DECODE_OK) {
        n->stats.rx_bad_frames++;
        return;
    }
    if (m.panid != cfg(n)->panid) return;
    if (m.dst != cfg(n)->id) {
        n->stats.rx_foreign++;
        n->last_foreign_us = now_us(n);
        return;
    }
    switch (m.function) {
    case TWR_FC_POLL: on_poll(n, &m, rx_time); break;
    case TWR_FC_RESPONSE: on_response(n, &m, rx_time); break;
    case TWR_FC_FINAL: on_final(n, &m, rx_time); break;
    case TWR_FC_REPORT: on_report(n, &m); break;
    default: break;
    }
}

void locar_node_on_uwb_tx_done(locar_node_t *n, uint64_t tx_time)
{
    tx_kind_t kind = n->tx_pending;
    n->tx_pending = TX_NONE;
    uint16_t delay = cfg(n)->antenna_delay;
    switch (kind) {
    case TX_POLL:
        if (n->ini.phase == TWR_I_POLL_SENT) {
            n->ini.poll_tx = dw_tx_compensate(tx_time, delay);
            n->ini.tx_stamped = true;
        }
        break;
    case TX_RESPONSE:
        if (n->rsp.phase == TWR_R_RESP_SENT) {
            /* the response went out when the delayed-TX arithmetic said it would */
            if (dw_tx_compensate(tx_time, delay) != n->rsp.resp_tx) responder_finish(n);
            else n->rsp.tx_stamped = true;
        }
        break;
    case TX_FINAL:
        if (n->ini.phase == TWR_I_FINAL_SENT && dw_tx_compensate(tx_time, delay) != n->ini.final_tx)
            initiator_finish(n, false);
        break;
    default: break;
    }
}

/* ---------------------------------------------------------------- BLE discovery */

static void on_evict(void *ctx, const neighbor_t *nb)
{
    locar_node_t *n = ctx;
    n->stats.evictions++;
    emit_drop(n, nb->id, DROP_TIMEOUT);
}

void locar_node_on_ble_advert(locar_node_t *n, const uint8_t *payload, size_t len, int8_t rssi)
{
    if (!n->scanning) return;
    advert_t a;
    if (!advert_parse(payload, len, &a) || a.panid != cfg(n)->panid) return;
    n->stats.adverts++;
    uint16_t evicted = 0;
    nt_result_t r = nt_on_advert(&n->nt, cfg(n)->id, a.id, rssi, (a.flags & ADV_FLAG_WANTS_RANGING) != 0, now_ms(n),
                                 cfg(n)->rssi_threshold, (evict_scheme_t)cfg(n)->evict, &evicted);
    neighbor_t *nb = nt_find(&n->nt, a.id);
    if (nb) nb->uwb_on = (a.flags & ADV_FLAG_UWB_ON) != 0;
    if (r == NT_ADDED_EVICTED) {
        n->stats.evictions++;
        emit_drop(n, evicted, DROP_EVICTED);
    }
    if ((a.flags & ADV_FLAG_WANTS_RANGING) && r <= NT_ADDED_EVICTED) {
        n->wake_until_ms = now_ms(n) + cfg(n)->timeout_ms;
        if (n->power.state != PWR_ACTIVE) apply_state(n);
    }
}

/* ---------------------------------------------------------------- timers */

void locar_node_on_timer(locar_node_t *n, locar_timer_t timer)
{
    switch (timer) {
    case TIMER_POLL: start_poll(n); break;
    case TIMER_TWR_TIMEOUT:
        if (n->ini.phase != TWR_IDLE) {
            n->stats.timeouts++;
            initiator_finish(n, false);
        }
        break;
    case TIMER_RESP_TIMEOUT: responder_finish(n); break;
    case TIMER_HOUSEKEEPING: {
        uint32_t t = now_ms(n);
        nt_expire(&n->nt, t, cfg(n)->timeout_ms, on_evict, n);
        if (t - n->last_sort_ms >= RSSI_SORT_PERIOD_MS) {
            nt_sort(&n->nt);
            n->last_sort_ms = t;
        }
        apply_state(n); /* wake timeout expiry */
        n->hal->timer_start(n->hal->ctx, TIMER_HOUSEKEEPING, HOUSEKEEPING_PERIOD_MS * 1000u);
        break;
    }
    case TIMER_REPORT:
        flush_reports(n);
        n->hal->timer_start(n->hal->ctx, TIMER_REPORT, REPORT_PERIOD_MS * 1000u);
        break;
    case TIMER_SCAN:
        if (n->power.state != PWR_IDLE) break;
        set_scan(n, !n->scanning);
        n->hal->timer_start(n->hal->ctx, TIMER_SCAN,
                            (n->scanning ? IDLE_SCAN_WINDOW_MS : IDLE_SCAN_INTERVAL_MS - IDLE_SCAN_WINDOW_MS) * 1000u);
        break;
    default: break;
    }
}

/* ---------------------------------------------------------------- AT commands */

typedef struct {
    locar_node_t *n;
    const at_command_t *cmd;
    textbuf_t *tb;
} ctx_t;

typedef bool (*handler_t)(ctx_t *c);

static bool fail(ctx_t *c, const char *fmt, const char *detail)
{
    textbuf_printf(c->tb, "ERROR %s: ", c->cmd->name);
    textbuf_printf(c->tb, fmt, detail);
    textbuf_printf(c->tb, "\r\n");
    return false;
}

static bool save(ctx_t *c)
{
    if (!settings_save(&c->n->store, &c->n->flash)) {
        emit_error(c->n, ERR_FLASH, "settings flash write failed");
        textbuf_printf(c->tb, "ERROR %s: flash write failed, setting applied but not saved\r\n", c->cmd->name);
        return false;
    }
    return true;
}

#define NUMERIC_SETTING(fname, field, min, max, expect, after)                                  \
    static bool fname(ctx_t *c)                                                                 \
    {                                                                                           \
        long v;                                                                                 \
        if (c->cmd->argc == 0 || c->cmd->argc > 1 ||                                            \
            !at_parse_int(c->cmd->args[0], (min), (max), &v)) {                                 \
            if (c->cmd->argc == 0) {                                                            \
                textbuf_printf(c->tb, "+%s:%ld\r\n", c->cmd->name, (long)cfg(c->n)->field);     \
                return true;                                                                    \
            }                                                                                   \
            return fail(c, "expected %s", expect);                                              \
        }                                                                                       \
        cfg(c->n)->field = (__typeof__(cfg(c->n)->field))v;                                     \
        after;                                                                                  \
        return save(c);                                                                         \
    }

static void restart_uwb(locar_node_t *n)
{
    if (n->uwb_powered) {
        uwb_apply(n, false);
        apply_state(n);
    } else {
        update_advert(n);
    }
}

static bool valid_channel(long v) { return (v >= 1 && v <= 5) || v == 7; }

NUMERIC_SETTING(cmd_bootmode, bootmode, 0, 2, "0 (off), 1 (BLE) or 2 (BLE+UWB)", (void)0)
NUMERIC_SETTING(cmd_txpower, txpower, 0, 1, "0 (normal) or 1 (boosted)", restart_uwb(c->n))
NUMERIC_SETTING(cmd_timeout, timeout_ms, 1000, 60000, "1000..60000 ms", (void)0)
NUMERIC_SETTING(cmd_streammode, streammode, 0, 1, "0 (all neighbours) or 1 (updated only)", (void)0)
NUMERIC_SETTING(cmd_twrmode, twrmode, 0, 1, "0 (SS-TWR) or 1 (DS-TWR)", (void)0)
NUMERIC_SETTING(cmd_ledmode, ledmode, 0, 2, "0 (off), 1 (status) or 2 (ranging activity)", update_leds(c->n))
NUMERIC_SETTING(cmd_format, format, 0, 3, "0 (text), 1 (JSON), 2 (binary frames) or 3 (binary frames, protobuf ranges)", (void)0)
NUMERIC_SETTING(cmd_calibrate, antenna_delay, 0, 65535, "antenna delay 0..65535 DW1000 time units", (void)0)
NUMERIC_SETTING(cmd_evict, evict, 0, 2, "0 (weakest RSSI), 1 (oldest) or 2 (none: keep existing)", (void)0)
NUMERIC_SETTING(cmd_rssi, rssi_threshold, -120, 0, "RSSI threshold -120..0 dBm", (void)0)

static bool cmd_id(ctx_t *c)
{
    long v;
    if (c->cmd->argc == 0) {
        textbuf_printf(c->tb, "+ID:%u\r\n", cfg(c->n)->id);
        return true;
    }
    if (c->cmd->argc != 1 || !at_parse_int(c->cmd->args[0], 1, 0xFFFE, &v))
        return fail(c, "expected %s", "a node id 1..65534 (0 and 65535 are reserved)");
    cfg(c->n)->id = (uint16_t)v;
    nt_remove(&c->n->nt, (uint16_t)v);
    restart_uwb(c->n);
    return save(c);
}

static bool cmd_channel(ctx_t *c)
{
    long v;
    if (c->cmd->argc == 0) {
        textbuf_printf(c->tb, "+CHANNEL:%u\r\n", cfg(c->n)->channel);
        return true;
    }
    if (c->cmd->argc != 1 || !at_parse_int(c->cmd->args[0], 1, 7, &v) || !valid_channel(v))
        return fail(c, "expected %s", "a DW1000 channel: 1, 2, 3, 4, 5 or 7");
    cfg(c->n)->channel = (uint8_t)v;
    restart_uwb(c->n);
    return save(c);
}

static bool cmd_panid(ctx_t *c)
{
    long v;
    if (c->cmd->argc == 0) {
        textbuf_printf(c->tb, "+PANID:0x%04X\r\n", cfg(c->n)->panid);
        return true;
    }
    if (c->cmd->argc != 1 || !at_parse_int(c->cmd->args[0], 0, 0xFFFE, &v))
        return fail(c, "expected %s", "a PAN id 0..0xFFFE (decimal or 0x hex)");
    cfg(c->n)->panid = (uint16_t)v;
    restart_uwb(c->n);
    return save(c);
}

static bool cmd_rate(ctx_t *c)
{
    long v;
    if (c->cmd->argc == 0) {
        if (cfg(c->n)->rate_ms == RATE_AUTO) textbuf_printf(c->tb, "+RATE:AUTO,%lu\r\n", (unsigned long)locar_node_period_ms(c->n));
        else textbuf_printf(c->tb, "+RATE:%u\r\n", cfg(c->n)->rate_ms);
        return true;
    }
    const char *expect = "0 (listen only), 10..10000 ms, or AUTO (T_UWB from the density table)";
    if (c->cmd->argc != 1) return fail(c, "expected %s", expect);
    const char *a = c->cmd->args[0];
    if ((a[0] == 'A' || a[0] == 'a') && (a[1] == 'U' || a[1] == 'u') && (a[2] == 'T' || a[2] == 't') &&
        (a[3] == 'O' || a[3] == 'o') && a[4] == '\0')
        v = RATE_AUTO;
    else if (!at_parse_int(a, 0, 10000, &v) || (v > 0 && v < 10))
        return fail(c, "expected %s", expect);
    cfg(c->n)->rate_ms = (uint16_t)v;
    stop_polling(c->n);
    if (c->n->power.state == PWR_ACTIVE && c->n->uwb_wish && v != 0) arm_poll(c->n, 1000u);
    update_advert(c->n);
    return save(c);
}

static bool no_args(ctx_t *c)
{
    if (c->cmd->argc) {
        fail(c, "%s", "takes no argument");
        return false;
    }
    return true;
}

static bool cmd_startble(ctx_t *c)
{
    if (!no_args(c)) return false;
    c->n->ble_on = true;
    apply_state(c->n);
    return true;
}

static bool cmd_stopble(ctx_t *c)
{
    if (!no_args(c)) return false;
    c->n->ble_on = false;
    c->n->uwb_wish = false; /* ranging needs discovery */
    apply_state(c->n);
    return true;
}

static bool cmd_startuwb(ctx_t *c)
{
    if (!no_args(c)) return false;
    c->n->ble_on = true;
    c->n->uwb_wish = true;
    apply_state(c->n);
    return true;
}

static bool cmd_stopuwb(ctx_t *c)
{
    if (!no_args(c)) return false;
    c->n->uwb_wish = false;
    apply_state(c->n);
    return true;
}

static bool cmd_status(ctx_t *c)
{
    if (!no_args(c)) return false;
    locar_node_t *n = c->n;
    uint64_t t = now_us(n);
    textbuf_printf(c->tb,
                   "+STATUS:state=%s,ble=%d,uwb=%d,wish=%d,neighbors=%u,period_ms=%lu,uptime_ms=%lu,"
                   "t_off_ms=%lu,t_idle_ms=%lu,t_active_ms=%lu,energy_mj=%lu,",
                   power_state_name(n->power.state), n->ble_on, n->uwb_powered, n->uwb_wish, n->nt.count,
                   (unsigned long)locar_node_period_ms(n), (unsigned long)(t / 1000u),
                   (unsigned long)(power_time_in_us(&n->power, PWR_OFF, t) / 1000u),
                   (unsigned long)(power_time_in_us(&n->power, PWR_IDLE, t) / 1000u),
                   (unsigned long)(power_time_in_us(&n->power, PWR_ACTIVE, t) / 1000u),
                   (unsigned long)power_energy_mj(&n->power, t));
    textbuf_printf(c->tb,
                   "polls=%lu,ranges_i=%lu,ranges_r=%lu,failures=%lu,timeouts=%lu,deferrals=%lu,rejected=%lu,"
                   "responded=%lu,busy=%lu,bad_frames=%lu,evictions=%lu,settings=%s\r\n",
                   (unsigned long)n->stats.polls, (unsigned long)n->stats.ranges_initiator,
                   (unsigned long)n->stats.ranges_responder, (unsigned long)n->stats.failures,
                   (unsigned long)n->stats.timeouts, (unsigned long)n->stats.deferrals,
                   (unsigned long)n->stats.rejected, (unsigned long)n->stats.responded,
                   (unsigned long)n->stats.busy_ignored, (unsigned long)n->stats.rx_bad_frames,
                   (unsigned long)n->stats.evictions, settings_status_name(n->store.status));
    return true;
}

static bool cmd_version(ctx_t *c)
{
    if (!no_args(c)) return false;
    textbuf_printf(c->tb, "+VERSION:%d.%d.%d,report=%d,settings=%d,platform=%s\r\n", FW_VERSION_MAJOR,
                   FW_VERSION_MINOR, FW_VERSION_PATCH, REPORT_VERSION, SETTINGS_VERSION,
                   LOCAR_PLATFORM_NAME);
    return true;
}

static bool cmd_neighbors(ctx_t *c)
{
    if (!no_args(c)) return false;
    locar_node_t *n = c->n;
    uint32_t t = now_ms(n);
    textbuf_printf(c->tb, "+NEIGHBORS:%u\r\n", n->nt.count);
    for (uint8_t i = 0; i < n->nt.count; i++) {
        const neighbor_t *nb = &n->nt.entries[i];
        textbuf_printf(c->tb, "+NEIGHBOR:%u,%d,", nb->id, nb->rssi);
        if (nb->range_mm == NT_NO_RANGE) textbuf_printf(c->tb, "-,");
        else {
            long v = nb->range_mm;
            textbuf_printf(c->tb, "%s%ld.%03ld,", v < 0 ? "-" : "", (v < 0 ? -v : v) / 1000, (v < 0 ? -v : v) % 1000);
        }
        textbuf_printf(c->tb, "%lu,%d,%lu,%lu\r\n", (unsigned long)(t - nb->last_seen_ms), nb->wants_ranging,
                       (unsigned long)nb->ranges_ok, (unsigned long)nb->ranges_failed);
    }
    return true;
}

static bool cmd_time(ctx_t *c)
{
    if (!no_args(c)) return false;
    textbuf_printf(c->tb, "+TIME:%lu\r\n", (unsigned long)now_ms(c->n));
    return true;
}

static bool cmd_reset(ctx_t *c)
{
    if (!no_args(c)) return false;
    settings_defaults(cfg(c->n), c->n->default_id);
    if (!save(c)) return false;
    c->n->reboot_requested = true;
    return true;
}

static bool cmd_reboot(ctx_t *c)
{
    if (!no_args(c)) return false;
    c->n->reboot_requested = true;
    return true;
}

static bool cmd_help(ctx_t *c);

static const struct {
    const char *name;
    handler_t handler;
} COMMANDS[] = {
    {"ID", cmd_id},           {"STARTBLE", cmd_startble},     {"STOPBLE", cmd_stopble},
    {"STARTUWB", cmd_startuwb}, {"STOPUWB", cmd_stopuwb},     {"BOOTMODE", cmd_bootmode},
    {"RATE", cmd_rate},       {"CHANNEL", cmd_channel},       {"TXPOWER", cmd_txpower},
    {"TIMEOUT", cmd_timeout}, {"STREAMMODE", cmd_streammode}, {"TWRMODE", cmd_twrmode},
    {"LEDMODE", cmd_ledmode}, {"FORMAT", cmd_format},         {"STATUS", cmd_status},
    {"VERSION", cmd_version}, {"NEIGHBORS", cmd_neighbors},   {"CALIBRATE", cmd_calibrate},
    {"PANID", cmd_panid},     {"EVICT", cmd_evict},           {"RSSI", cmd_rssi},
    {"TIME", cmd_time},       {"RESET", cmd_reset},           {"REBOOT", cmd_reboot},
    {"HELP", cmd_help},
};

static bool cmd_help(ctx_t *c)
{
    textbuf_printf(c->tb, "+HELP:");
    for (size_t i = 0; i < sizeof COMMANDS / sizeof COMMANDS[0]; i++)
        textbuf_printf(c->tb, "%sAT+%s", i ? "," : "", COMMANDS[i].name);
    textbuf_printf(c->tb, "\r\n");
    return true;
}

bool locar_node_execute(locar_node_t *n, const char *line)
{
    textbuf_t tb;
    textbuf_init(&tb, n->reply, sizeof n->reply);
    at_command_t cmd;
    bool ok = false;
    switch (at_parse(line, &cmd)) {
    case AT_PARSE_EMPTY: n->reply[0] = '\0'; return true;
    case AT_PARSE_NOT_AT: textbuf_printf(&tb, "ERROR expected a command starting with AT+ (try AT+HELP)\r\n"); break;
    case AT_PARSE_BAD_NAME: textbuf_printf(&tb, "ERROR malformed command name (try AT+HELP)\r\n"); break;
    case AT_PARSE_TOO_MANY_ARGS:
        textbuf_printf(&tb, "ERROR too many or too long arguments (at most %d)\r\n", AT_MAX_ARGS);
        break;
    case AT_PARSE_OK:
        if (cmd.name[0] == '\0') {
            ok = true;
            break;
        }
        for (size_t i = 0; i < sizeof COMMANDS / sizeof COMMANDS[0]; i++) {
            if (strcmp(cmd.name, COMMANDS[i].name) == 0) {
                ctx_t c = {.n = n, .cmd = &cmd, .tb = &tb};
                ok = COMMANDS[i].handler(&c);
                goto done;
            }
        }
        textbuf_printf(&tb, "ERROR unknown command AT+%s (try AT+HELP)\r\n", cmd.name);
        break;
    }
done:
    if (ok) textbuf_printf(&tb, "OK\r\n");
    if (tb.truncated) { /* never leave a reply without its final line */
        static const char tail[] = "\r\nERROR reply truncated\r\n";
        size_t at = sizeof n->reply - sizeof tail;
        memcpy(n->reply + at, tail, sizeof tail);
        ok = false;
    }
    return ok;
}

static void reply(locar_node_t *n)
{
    size_t len = strlen(n->reply);
    if (len == 0) return;
    if (binary(n)) emit_frame(n, FRAME_REPLY, (const uint8_t *)n->reply, len > FRAME_MAX_PAYLOAD ? FRAME_MAX_PAYLOAD : len);
    else emit_text(n, n->reply, len);
}

void locar_node_on_uart_rx(locar_node_t *n, const uint8_t *data, size_t len)
{
    for (size_t i = 0; i < len; i++) {
        at_line_status_t s = at_line_feed(&n->line, data[i]);
        if (s == AT_LINE_PENDING) continue;
        if (s == AT_LINE_READY) {
            locar_node_execute(n, n->line.buf);
        } else {
            n->stats.uart_bad_lines++;
            textbuf_t tb;
            textbuf_init(&tb, n->reply, sizeof n->reply);
            textbuf_printf(&tb, s == AT_LINE_TOO_LONG ? "ERROR line too long (max %d characters), discarded\r\n"
                                                      : "ERROR line held non-printable bytes, discarded\r\n",
                           AT_LINE_MAX - 1);
        }
        reply(n);
        if (n->reboot_requested) {
            n->reboot_requested = false;
            n->hal->reboot(n->hal->ctx);
            return; /* the port re-initialises; remaining bytes belong to the old life */
        }
    }
}

/* ---------------------------------------------------------------- boot */

static bool flash_read(void *ctx, uint32_t off, void *buf, size_t len)
{
    const locar_hal_t *h = ctx;
    return h->flash_read(h->ctx, off, buf, len);
}

static bool flash_write(void *ctx, uint32_t off, const void *buf, size_t len)
{
    const locar_hal_t *h = ctx;
    return h->flash_erase_write(h->ctx, off, buf, len);
}

void locar_node_init(locar_node_t *n, const locar_hal_t *hal, reset_reason_t reason, uint16_t default_id)
{
    memset(n, 0, sizeof *n);
    n->hal = hal;
    n->reset_reason = reason;
    n->default_id = default_id;
    n->flash = (settings_flash_t){.ctx = (void *)hal, .read = flash_read, .erase_write = flash_write};
    settings_load(&n->store, &n->flash, default_id);
    at_line_init(&n->line);
    nt_init(&n->nt);
    sched_init(&n->sched);
    n->next_seq = (uint8_t)hal->rng(hal->ctx);
    n->last_foreign_us = 0;
    power_init(&n->power, PWR_OFF, now_us(n));
    n->last_sort_ms = now_ms(n);
    emit_boot(n);
    n->ble_on = cfg(n)->bootmode >= BOOTMODE_BLE;
    n->uwb_wish = cfg(n)->bootmode == BOOTMODE_BLE_UWB;
    n->hal->ble_advertise(n->hal->ctx, NULL, 0, 0);
    apply_state(n);
    hal->timer_start(hal->ctx, TIMER_HOUSEKEEPING, HOUSEKEEPING_PERIOD_MS * 1000u);
    hal->timer_start(hal->ctx, TIMER_REPORT, REPORT_PERIOD_MS * 1000u);
}
