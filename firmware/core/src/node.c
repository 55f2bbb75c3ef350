/* The node application: discovery, power states, ranging exchanges, reports and boot.
 * The AT command handlers are in node_commands.c. */
#include "locar/node.h"

#include <string.h>

#include "locar/advert.h"
#include "locar/pbenc.h"
#include "node_internal.h"

#define REPLY_DELAY_TICKS ((uint64_t)(TWR_REPLY_DELAY_US * DW_TICKS_PER_US))
#define DISTANCE_REJECTED INT32_MIN

uint32_t node_now_ms(const locar_node_t *n) { return (uint32_t)(n->hal->now_us(n->hal->ctx) / 1000u); }
uint64_t node_now_us(const locar_node_t *n) { return n->hal->now_us(n->hal->ctx); }
settings_t *node_cfg(locar_node_t *n) { return &n->store.values; }

/* ---------------------------------------------------------------- output */

void node_emit_frame(locar_node_t *n, uint8_t type, const uint8_t *payload, size_t len)
{
    size_t total = frame_encode(type, payload, len, n->out, sizeof n->out);
    if (total) n->hal->uart_write(n->hal->ctx, n->out, total);
}

void node_emit_text(locar_node_t *n, const char *text, size_t len)
{
    n->hal->uart_write(n->hal->ctx, (const uint8_t *)text, len);
}

bool node_binary(locar_node_t *n) { return node_cfg(n)->format >= FORMAT_BINARY; }
static bool json(locar_node_t *n) { return node_cfg(n)->format == FORMAT_JSON; }

void node_emit_error(locar_node_t *n, uint8_t code, const char *text)
{
    if (node_binary(n)) {
        uint8_t p[96];
        size_t len = payload_error(node_now_ms(n), code, text, p, sizeof p);
        node_emit_frame(n, FRAME_ERROR, p, len);
    } else {
        char buf[160];
        textbuf_t tb;
        textbuf_init(&tb, buf, sizeof buf);
        text_error(&tb, json(n), node_now_ms(n), code, text);
        node_emit_text(n, buf, tb.len);
    }
}

/* A rejected TWR result as an asynchronous error, at most one per second (a badly wrong antenna delay
 * would otherwise flood the UART). */
static void report_rejected(locar_node_t *n, uint16_t peer, twr_result_t r)
{
    n->stats.rejected++;
    uint32_t t = node_now_ms(n);
    if (n->last_reject_report_ms && t - n->last_reject_report_ms < 1000u) return;
    n->last_reject_report_ms = t ? t : 1;
    char text[64];
    textbuf_t tb;
    textbuf_init(&tb, text, sizeof text);
    textbuf_printf(&tb, "twr result with %u rejected: %s", peer, twr_result_name(r));
    node_emit_error(n, ERR_TWR_REJECTED, text);
}

static void emit_drop(locar_node_t *n, uint16_t peer, uint8_t reason)
{
    if (node_binary(n)) {
        uint8_t p[8];
        size_t len = payload_drop(node_now_ms(n), peer, reason, p, sizeof p);
        node_emit_frame(n, FRAME_DROP, p, len);
    } else {
        char buf[96];
        textbuf_t tb;
        textbuf_init(&tb, buf, sizeof buf);
        text_drop(&tb, json(n), node_now_ms(n), peer, reason);
        node_emit_text(n, buf, tb.len);
    }
}

static void emit_boot(locar_node_t *n)
{
    boot_info_t b = {.id = node_cfg(n)->id,
                     .fw_major = FW_VERSION_MAJOR,
                     .fw_minor = FW_VERSION_MINOR,
                     .fw_patch = FW_VERSION_PATCH,
                     .reset_reason = (uint8_t)n->reset_reason,
                     .settings_status = (uint8_t)n->store.status,
                     .t_ms = node_now_ms(n)};
    if (node_binary(n)) {
        uint8_t p[12];
        size_t len = payload_boot(&b, p, sizeof p);
        node_emit_frame(n, FRAME_BOOT, p, len);
    } else {
        char buf[160];
        textbuf_t tb;
        textbuf_init(&tb, buf, sizeof buf);
        text_boot(&tb, json(n), &b);
        node_emit_text(n, buf, tb.len);
    }
}

static void emit_ranges(locar_node_t *n, const range_entry_t *e, size_t count)
{
    if (count == 0) return;
    if (node_cfg(n)->format == FORMAT_PROTOBUF) {
        uint8_t p[FRAME_MAX_PAYLOAD];
        size_t len = 0;
        for (size_t i = 0; i < count; i++) {
            uint8_t rec[112];
            size_t k = pb_range_record(node_cfg(n)->id, ++n->pb_sequence, node_now_ms(n), &e[i], rec, sizeof rec);
            if (len + k > sizeof p) { /* frame full: send it and start the next */
                node_emit_frame(n, FRAME_RANGE_PB, p, len);
                len = 0;
            }
            memcpy(p + len, rec, k);
            len += k;
        }
        node_emit_frame(n, FRAME_RANGE_PB, p, len);
        return;
    }
    if (node_binary(n)) {
        uint8_t p[7 + 12 * NT_CAPACITY];
        size_t len = payload_range(node_cfg(n)->id, node_now_ms(n), e, count, p, sizeof p);
        node_emit_frame(n, FRAME_RANGE, p, len);
        return;
    }
    for (size_t i = 0; i < count; i++) {
        char buf[160];
        textbuf_t tb;
        textbuf_init(&tb, buf, sizeof buf);
        text_range(&tb, json(n), node_cfg(n)->id, &e[i]);
        node_emit_text(n, buf, tb.len);
    }
}

static void flush_reports(locar_node_t *n)
{
    if (!n->any_update) return;
    if (node_cfg(n)->streammode == 1) {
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
                                           .flags = RANGE_FLAG_DSTWR * (node_cfg(n)->twrmode == 1),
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
    uint32_t t = node_now_ms(n);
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
    if (node_cfg(n)->ledmode == 2) n->hal->led_set(n->hal->ctx, 1, (n->stats.ranges_initiator + n->stats.ranges_responder) & 1);
}

/* ---------------------------------------------------------------- radios and power states */

void node_update_advert(locar_node_t *n)
{
    if (n->power.state == PWR_OFF) {
        if (n->adv_valid) n->hal->ble_advertise(n->hal->ctx, NULL, 0, 0);
        n->adv_valid = false;
        return;
    }
    advert_t a = {.id = node_cfg(n)->id, .flags = 0, .panid = node_cfg(n)->panid};
    if (n->uwb_wish) a.flags |= ADV_FLAG_WANTS_RANGING;
    if (n->uwb_powered) a.flags |= ADV_FLAG_UWB_ON;
    if (node_cfg(n)->rate_ms == 0) a.flags |= ADV_FLAG_LISTEN_ONLY;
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

void node_uwb_apply(locar_node_t *n, bool on)
{
    if (on && !n->uwb_powered) {
        uwb_config_t c = {.channel = node_cfg(n)->channel,
                          .txpower = node_cfg(n)->txpower,
                          .panid = node_cfg(n)->panid,
                          .short_addr = node_cfg(n)->id};
        if (!n->hal->uwb_power(n->hal->ctx, true, &c)) {
            node_emit_error(n, ERR_UWB, "uwb radio did not start");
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

void node_arm_poll(locar_node_t *n, uint32_t delay_us)
{
    n->polling = true;
    n->hal->timer_start(n->hal->ctx, TIMER_POLL, delay_us);
}

void node_stop_polling(locar_node_t *n)
{
    n->polling = false;
    n->hal->timer_stop(n->hal->ctx, TIMER_POLL);
}

void node_update_leds(locar_node_t *n)
{
    bool on = node_cfg(n)->ledmode != 0;
    n->hal->led_set(n->hal->ctx, 0, on && n->power.state != PWR_OFF);
    if (node_cfg(n)->ledmode != 2) n->hal->led_set(n->hal->ctx, 1, on && n->power.state == PWR_ACTIVE);
}

/* Brings radios, scanning and timers in line with the wanted power state. */
void node_apply_state(locar_node_t *n)
{
    bool woken = (int32_t)(n->wake_until_ms - node_now_ms(n)) > 0;
    pwr_state_t want = power_decide(n->ble_on, n->uwb_wish, woken);
    bool changed = power_set(&n->power, want, node_now_us(n));
    switch (want) {
    case PWR_OFF:
        node_uwb_apply(n, false);
        set_scan(n, false);
        n->hal->timer_stop(n->hal->ctx, TIMER_SCAN);
        node_stop_polling(n);
        break;
    case PWR_IDLE:
        node_uwb_apply(n, false);
        node_stop_polling(n);
        if (changed) { /* start the scan duty cycle with a window */
            set_scan(n, true);
            n->hal->timer_start(n->hal->ctx, TIMER_SCAN, IDLE_SCAN_WINDOW_MS * 1000u);
        }
        break;
    case PWR_ACTIVE:
        node_uwb_apply(n, true);
        n->hal->timer_stop(n->hal->ctx, TIMER_SCAN);
        set_scan(n, true);
        /* also when already ACTIVE (woken by a neighbour) and the wish comes now */
        if (!n->polling && n->uwb_wish && node_cfg(n)->rate_ms != 0)
            node_arm_poll(n, n->hal->rng(n->hal->ctx) % (locar_node_period_ms(n) * 1000u + 1u));
        break;
    }
    node_update_advert(n);
    node_update_leds(n);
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
        if (n->uwb_wish && node_cfg(n)->rate_ms != 0)
            node_arm_poll(n, sched_next_delay_us(&n->sched, locar_node_period_ms(n), n->hal->rng(n->hal->ctx)));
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
        node_now_us(n) - n->last_foreign_us < SCHED_BUSY_WINDOW_US) {
        /* channel busy (own exchange or overheard one): defer without counting a failure */
        n->sched.deferrals++;
        n->stats.deferrals++;
        node_arm_poll(n, sched_defer_us(rnd));
        return;
    }
    int idx = sched_pick(&n->sched, &n->nt);
    node_arm_poll(n, sched_next_delay_us(&n->sched, period, rnd));
    if (idx < 0) return;
    n->ini = (twr_session_t){.phase = TWR_I_POLL_SENT,
                             .peer = n->nt.entries[idx].id,
                             .seq = n->next_seq++,
                             .mode = node_cfg(n)->twrmode};
    twr_msg_t m = {.seq = n->ini.seq,
                   .panid = node_cfg(n)->panid,
                   .dst = n->ini.peer,
                   .src = node_cfg(n)->id,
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
    uint16_t delay = node_cfg(n)->antenna_delay;
    uint64_t at = dw_add(raw_rx, REPLY_DELAY_TICKS) & DW_DELAYED_TX_MASK;
    n->rsp = (twr_session_t){.phase = TWR_R_RESP_SENT,
                             .peer = m->src,
                             .seq = m->seq,
                             .mode = m->mode ? 1 : 0,
                             .poll_rx = dw_rx_compensate(raw_rx, delay),
                             .resp_tx = dw_tx_compensate(at, delay)};
    twr_msg_t r = {.seq = m->seq, .panid = node_cfg(n)->panid, .dst = m->src, .src = node_cfg(n)->id,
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
    twr_msg_t rep = {.seq = seq, .panid = node_cfg(n)->panid, .dst = peer, .src = node_cfg(n)->id,
                     .function = TWR_FC_REPORT, .distance_mm = mm};
    send_frame(n, &rep, UWB_TX_NOW, TX_REPORT);
}

static void on_response(locar_node_t *n, const twr_msg_t *m, uint64_t raw_rx)
{
    if (n->ini.phase != TWR_I_POLL_SENT || !n->ini.tx_stamped || m->src != n->ini.peer || m->seq != n->ini.seq)
        return;
    uint16_t delay = node_cfg(n)->antenna_delay;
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
    twr_msg_t f = {.seq = n->ini.seq, .panid = node_cfg(n)->panid, .dst = n->ini.peer, .src = node_cfg(n)->id,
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
                        .final_rx = dw_rx_compensate(raw_rx, node_cfg(n)->antenna_delay)};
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
    if (m.panid != node_cfg(n)->panid) return;
    if (m.dst != node_cfg(n)->id) {
        n->stats.rx_foreign++;
        n->last_foreign_us = node_now_us(n);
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
    uint16_t delay = node_cfg(n)->antenna_delay;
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
    if (!advert_parse(payload, len, &a) || a.panid != node_cfg(n)->panid) return;
    n->stats.adverts++;
    uint16_t evicted = 0;
    nt_result_t r = nt_on_advert(&n->nt, node_cfg(n)->id, a.id, rssi, (a.flags & ADV_FLAG_WANTS_RANGING) != 0, node_now_ms(n),
                                 node_cfg(n)->rssi_threshold, (evict_scheme_t)node_cfg(n)->evict, &evicted);
    neighbor_t *nb = nt_find(&n->nt, a.id);
    if (nb) nb->uwb_on = (a.flags & ADV_FLAG_UWB_ON) != 0;
    if (r == NT_ADDED_EVICTED) {
        n->stats.evictions++;
        emit_drop(n, evicted, DROP_EVICTED);
    }
    if ((a.flags & ADV_FLAG_WANTS_RANGING) && r <= NT_ADDED_EVICTED) {
        n->wake_until_ms = node_now_ms(n) + node_cfg(n)->timeout_ms;
        if (n->power.state != PWR_ACTIVE) node_apply_state(n);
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
        uint32_t t = node_now_ms(n);
        nt_expire(&n->nt, t, node_cfg(n)->timeout_ms, on_evict, n);
        if (t - n->last_sort_ms >= RSSI_SORT_PERIOD_MS) {
            nt_sort(&n->nt);
            n->last_sort_ms = t;
        }
        node_apply_state(n); /* wake timeout expiry */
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
    power_init(&n->power, PWR_OFF, node_now_us(n));
    n->last_sort_ms = node_now_ms(n);
    emit_boot(n);
    n->ble_on = node_cfg(n)->bootmode >= BOOTMODE_BLE;
    n->uwb_wish = node_cfg(n)->bootmode == BOOTMODE_BLE_UWB;
    n->hal->ble_advertise(n->hal->ctx, NULL, 0, 0);
    node_apply_state(n);
    hal->timer_start(hal->ctx, TIMER_HOUSEKEEPING, HOUSEKEEPING_PERIOD_MS * 1000u);
    hal->timer_start(hal->ctx, TIMER_REPORT, REPORT_PERIOD_MS * 1000u);
}
