#include "simnet.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { EV_BOOT, EV_TIMER, EV_UWB_RX, EV_UWB_TXDONE, EV_BLE_ADV };

typedef struct {
    uint64_t t_ps;
    uint64_t order; /* FIFO among equal times: determinism */
    uint8_t kind;
    uint8_t timer;
    uint8_t len;
    int node;
    uint32_t gen;
    uint64_t raw;
    air_delivery_t d;
    uint8_t frame[TWR_FRAME_MAX];
} event_t;

typedef struct {
    sim_t *sim;
    int index;
    locar_hal_t hal;
    locar_node_t node;
    uint8_t flash[2 * SETTINGS_SLOT_SIZE];
    uint32_t timer_gen[TIMER_COUNT];
    bool booted, reboot;
    uint64_t rng;
    uint8_t adv[32];
    size_t adv_len;
    uint32_t adv_interval_ms;
    uint32_t adv_gen;
    bool tx_busy;
    char line[512];
    size_t line_len;
} sim_node_t;

struct sim {
    air_t air;
    int count;
    uint64_t now_ps;
    uint64_t order;
    event_t *heap;
    size_t heap_len, heap_cap;
    sim_node_t nodes[SIM_MAX_NODES];
    sim_pair_t pairs[SIM_MAX_NODES][SIM_MAX_NODES];
    uint64_t discovered[SIM_MAX_NODES][SIM_MAX_NODES];
    uint32_t drops[SIM_MAX_NODES][SIM_MAX_NODES];
    uint32_t errors[SIM_MAX_NODES];
    bool capturing;
    char capture[8192];
    size_t capture_len;
    bool echo;
};

/* ------------------------------------------------------------------ event heap */

static bool before(const event_t *a, const event_t *b)
{
    return a->t_ps < b->t_ps || (a->t_ps == b->t_ps && a->order < b->order);
}

static void push(sim_t *s, event_t e)
{
    if (s->heap_len == s->heap_cap) {
        s->heap_cap = s->heap_cap ? 2 * s->heap_cap : 1024;
        s->heap = realloc(s->heap, s->heap_cap * sizeof *s->heap);
        if (!s->heap) abort();
    }
    e.order = s->order++;
    size_t i = s->heap_len++;
    while (i > 0) {
        size_t p = (i - 1) / 2;
        if (!before(&e, &s->heap[p])) break;
        s->heap[i] = s->heap[p];
        i = p;
    }
    s->heap[i] = e;
}

static event_t pop(sim_t *s)
{
    event_t top = s->heap[0];
    event_t last = s->heap[--s->heap_len];
    size_t i = 0;
    for (;;) {
        size_t l = 2 * i + 1, r = l + 1, m = i;
        const event_t *cand = &last;
        if (l < s->heap_len && before(&s->heap[l], cand)) m = l, cand = &s->heap[l];
        if (r < s->heap_len && before(&s->heap[r], cand)) m = r;
        if (m == i) break;
        s->heap[i] = s->heap[m];
        i = m;
    }
    if (s->heap_len) s->heap[i] = last;
    return top;
}

/* ------------------------------------------------------------------ HAL */

static uint64_t splitmix(uint64_t *x)
{
    uint64_t z = (*x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static int index_of_id(const sim_t *s, uint16_t id)
{
    for (int i = 0; i < s->count; i++)
        if (s->nodes[i].node.store.values.id == id) return i;
    return -1;
}

static void parse_line(sim_node_t *sn, const char *line)
{
    sim_t *s = sn->sim;
    unsigned long t;
    unsigned self, peer;
    double range;
    int rssi;
    char role;
    if (sscanf(line, "+RANGE:1,%lu,%u,%u,%lf,%d,%c", &t, &self, &peer, &range, &rssi, &role) == 6) {
        int j = index_of_id(s, (uint16_t)peer);
        if (j < 0) return;
        double truth = air_distance(&s->air, sn->index, j);
        sim_pair_t *p = &s->pairs[sn->index][j];
        double err = range - truth;
        if (p->count == 0) p->first_ps = s->now_ps;
        p->count++;
        p->sum_err += err;
        p->sum_abs_err += fabs(err);
        if (fabs(err) > p->max_abs_err) p->max_abs_err = fabs(err);
    } else if (strncmp(line, "+ERROR:1,", 9) == 0) {
        s->errors[sn->index]++;
    } else if (sscanf(line, "+DROP:1,%lu,%u", &t, &peer) == 2) {
        int j = index_of_id(s, (uint16_t)peer);
        if (j >= 0) s->drops[sn->index][j]++;
    }
}

static void h_uart(void *ctx, const uint8_t *data, size_t len)
{
    sim_node_t *sn = ctx;
    sim_t *s = sn->sim;
    if (s->capturing) {
        size_t n = len;
        if (s->capture_len + n >= sizeof s->capture) n = sizeof s->capture - s->capture_len - 1;
        memcpy(s->capture + s->capture_len, data, n);
        s->capture_len += n;
        s->capture[s->capture_len] = '\0';
    }
    for (size_t i = 0; i < len; i++) {
        char c = (char)data[i];
        if (c == '\n') {
            sn->line[sn->line_len] = '\0';
            if (s->echo) printf("[%u %.3f] %s\n", sn->node.store.values.id, s->now_ps / 1e12, sn->line);
            parse_line(sn, sn->line);
            sn->line_len = 0;
        } else if (c != '\r' && sn->line_len + 1 < sizeof sn->line) {
            sn->line[sn->line_len++] = c;
        }
    }
}

static uint64_t h_now_us(void *ctx)
{
    sim_node_t *sn = ctx;
    return sn->sim->now_ps / AIR_PS_PER_US;
}

static void h_timer_start(void *ctx, locar_timer_t timer, uint32_t delay_us)
{
    sim_node_t *sn = ctx;
    event_t e = {.t_ps = sn->sim->now_ps + (uint64_t)delay_us * AIR_PS_PER_US,
                 .kind = EV_TIMER,
                 .timer = (uint8_t)timer,
                 .node = sn->index,
                 .gen = ++sn->timer_gen[timer]};
    push(sn->sim, e);
}

static void h_timer_stop(void *ctx, locar_timer_t timer)
{
    sim_node_t *sn = ctx;
    sn->timer_gen[timer]++;
}

static bool h_flash_read(void *ctx, uint32_t off, void *buf, size_t len)
{
    sim_node_t *sn = ctx;
    if (off + len > sizeof sn->flash) return false;
    memcpy(buf, sn->flash + off, len);
    return true;
}

static bool h_flash_write(void *ctx, uint32_t off, const void *buf, size_t len)
{
    sim_node_t *sn = ctx;
    if (off + SETTINGS_SLOT_SIZE > sizeof sn->flash || len > SETTINGS_SLOT_SIZE) return false;
    memset(sn->flash + off, 0xFF, SETTINGS_SLOT_SIZE);
    memcpy(sn->flash + off, buf, len);
    return true;
}

static void h_led(void *ctx, uint8_t led, bool on) {}

static uint32_t h_rng(void *ctx)
{
    sim_node_t *sn = ctx;
    return (uint32_t)splitmix(&sn->rng);
}

static void h_reboot(void *ctx)
{
    sim_node_t *sn = ctx;
    sn->reboot = true;
}

static bool h_uwb_power(void *ctx, bool on, const uwb_config_t *config)
{
    sim_node_t *sn = ctx;
    sn->sim->air.nodes[sn->index].uwb_on = on;
    if (!on) sn->sim->air.nodes[sn->index].rx_on = false;
    return true;
}

static void h_uwb_rx(void *ctx, bool on)
{
    sim_node_t *sn = ctx;
    sn->sim->air.nodes[sn->index].rx_on = on;
}

static uint64_t h_uwb_time(void *ctx)
{
    sim_node_t *sn = ctx;
    return air_device_time(&sn->sim->air, sn->index, sn->sim->now_ps);
}

static bool h_uwb_tx(void *ctx, const uint8_t *frame, size_t len, uint64_t at)
{
    sim_node_t *sn = ctx;
    sim_t *s = sn->sim;
    if (!s->air.nodes[sn->index].uwb_on || sn->tx_busy || len > TWR_FRAME_MAX) return false;
    air_delivery_t d[SIM_MAX_NODES];
    uint64_t raw_tx, done_ps;
    int n = air_uwb_transmit(&s->air, sn->index, len, at == UWB_TX_NOW ? AIR_NOW : at, s->now_ps, &raw_tx, &done_ps,
                             d, SIM_MAX_NODES);
    if (n < 0) return false;
    sn->tx_busy = true;
    push(s, (event_t){.t_ps = done_ps, .kind = EV_UWB_TXDONE, .node = sn->index, .raw = raw_tx});
    for (int i = 0; i < n; i++) {
        event_t e = {.t_ps = d[i].deliver_ps, .kind = EV_UWB_RX, .node = d[i].node, .d = d[i], .len = (uint8_t)len};
        memcpy(e.frame, frame, len);
        push(s, e);
    }
    return true;
}

static void schedule_adv(sim_node_t *sn, bool first)
{
    uint64_t base = first ? (splitmix(&sn->rng) % (sn->adv_interval_ms * 1000u)) : sn->adv_interval_ms * 1000u;
    uint64_t jitter = splitmix(&sn->rng) % 10000u; /* BLE advDelay 0..10 ms */
    push(sn->sim, (event_t){.t_ps = sn->sim->now_ps + (base + jitter) * AIR_PS_PER_US,
                            .kind = EV_BLE_ADV,
                            .node = sn->index,
                            .gen = sn->adv_gen});
}

static void h_ble_adv(void *ctx, const uint8_t *payload, size_t len, uint32_t interval_ms)
{
    sim_node_t *sn = ctx;
    sn->adv_gen++;
    sn->adv_len = len > sizeof sn->adv ? sizeof sn->adv : len;
    if (len) memcpy(sn->adv, payload, sn->adv_len);
    sn->adv_interval_ms = interval_ms;
    if (len) schedule_adv(sn, true);
}

static void h_ble_scan(void *ctx, bool on)
{
    sim_node_t *sn = ctx;
    sn->sim->air.nodes[sn->index].scanning = on;
}

/* ------------------------------------------------------------------ simulation */

static void boot(sim_node_t *sn, reset_reason_t reason)
{
    sim_t *s = sn->sim;
    for (int t = 0; t < TIMER_COUNT; t++) sn->timer_gen[t]++;
    sn->adv_gen++;
    sn->tx_busy = false;
    s->air.nodes[sn->index].uwb_on = false;
    s->air.nodes[sn->index].rx_on = false;
    s->air.nodes[sn->index].scanning = false;
    locar_node_init(&sn->node, &sn->hal, reason, s->air.nodes[sn->index].id);
    sn->booted = true;
}

static void after_event(sim_node_t *sn)
{
    if (sn->reboot) {
        sn->reboot = false;
        boot(sn, RESET_SOFTWARE);
    }
}

sim_t *sim_create(const air_params_t *params, const sim_node_cfg_t *cfgs, int count, uint64_t seed)
{
    if (count > SIM_MAX_NODES) return NULL;
    sim_t *s = calloc(1, sizeof *s);
    if (!s) return NULL;
    air_init(&s->air, params, seed);
    s->count = count;
    uint64_t r = seed ^ 0x5EED;
    for (int i = 0; i < count; i++) {
        const sim_node_cfg_t *c = &cfgs[i];
        uint16_t id = c->id ? c->id : (uint16_t)(i + 1);
        air_add_node(&s->air, id, c->pos, c->drift_ppb, splitmix(&r));
        sim_node_t *sn = &s->nodes[i];
        sn->sim = s;
        sn->index = i;
        sn->rng = splitmix(&r);
        memset(sn->flash, 0xFF, sizeof sn->flash);
        /* pre-program the settings a user would have set over AT before this run */
        settings_store_t st;
        settings_flash_t fl = {.ctx = sn, .read = h_flash_read, .erase_write = h_flash_write};
        settings_load(&st, &fl, id);
        st.values.bootmode = c->bootmode;
        st.values.rate_ms = c->rate_ms;
        settings_save(&st, &fl);
        sn->hal = (locar_hal_t){.ctx = sn,
                                .now_us = h_now_us,
                                .timer_start = h_timer_start,
                                .timer_stop = h_timer_stop,
                                .uart_write = h_uart,
                                .flash_read = h_flash_read,
                                .flash_erase_write = h_flash_write,
                                .led_set = h_led,
                                .rng = h_rng,
                                .reboot = h_reboot,
                                .uwb_power = h_uwb_power,
                                .uwb_rx_enable = h_uwb_rx,
                                .uwb_time = h_uwb_time,
                                .uwb_tx = h_uwb_tx,
                                .ble_advertise = h_ble_adv,
                                .ble_scan = h_ble_scan,
                                .twr_step_timeout_us = 3000};
        push(s, (event_t){.t_ps = c->boot_ps, .kind = EV_BOOT, .node = i});
    }
    return s;
}

void sim_destroy(sim_t *s)
{
    if (!s) return;
    free(s->heap);
    free(s);
}

static void note_discovery(sim_t *s, int receiver, int sender)
{
    if (s->discovered[receiver][sender]) return;
    if (nt_find(&s->nodes[receiver].node.nt, s->air.nodes[sender].id)) s->discovered[receiver][sender] = s->now_ps;
}

static void dispatch(sim_t *s, const event_t *e)
{
    sim_node_t *sn = &s->nodes[e->node];
    switch (e->kind) {
    case EV_BOOT: boot(sn, RESET_POWER_ON); break;
    case EV_TIMER:
        if (!sn->booted || e->gen != sn->timer_gen[e->timer]) return;
        locar_node_on_timer(&sn->node, (locar_timer_t)e->timer);
        break;
    case EV_UWB_TXDONE:
        sn->tx_busy = false;
        if (!sn->booted || !s->air.nodes[e->node].uwb_on) return;
        locar_node_on_uwb_tx_done(&sn->node, e->raw);
        break;
    case EV_UWB_RX:
        if (!sn->booted || !air_delivery_ok(&s->air, &e->d)) return;
        locar_node_on_uwb_rx(&sn->node, e->frame, e->len, e->d.raw_rx);
        break;
    case EV_BLE_ADV: {
        if (!sn->booted || e->gen != sn->adv_gen || sn->adv_len == 0) return;
        int rx[SIM_MAX_NODES];
        int8_t rssi[SIM_MAX_NODES];
        int n = air_ble_receivers(&s->air, e->node, rx, rssi, SIM_MAX_NODES);
        for (int i = 0; i < n; i++) {
            sim_node_t *r = &s->nodes[rx[i]];
            if (!r->booted) continue;
            locar_node_on_ble_advert(&r->node, sn->adv, sn->adv_len, rssi[i]);
            note_discovery(s, rx[i], e->node);
            after_event(r);
        }
        schedule_adv(sn, false);
        break;
    }
    }
    after_event(sn);
}

void sim_run_until(sim_t *s, uint64_t t_ps)
{
    while (s->heap_len && s->heap[0].t_ps <= t_ps) {
        event_t e = pop(s);
        s->now_ps = e.t_ps;
        dispatch(s, &e);
    }
    s->now_ps = t_ps;
}

uint64_t sim_now_ps(const sim_t *s) { return s->now_ps; }

const char *sim_command(sim_t *s, int node, const char *line)
{
    sim_node_t *sn = &s->nodes[node];
    if (!sn->booted) return ""; /* powered off: nobody answers */
    s->capturing = true;
    s->capture_len = 0;
    s->capture[0] = '\0';
    locar_node_on_uart_rx(&sn->node, (const uint8_t *)line, strlen(line));
    locar_node_on_uart_rx(&sn->node, (const uint8_t *)"\r\n", 2);
    after_event(sn);
    s->capturing = false;
    return s->capture;
}

air_t *sim_air(sim_t *s) { return &s->air; }
locar_node_t *sim_node(sim_t *s, int node) { return &s->nodes[node].node; }
const sim_pair_t *sim_pair(const sim_t *s, int a, int b) { return &s->pairs[a][b]; }
uint64_t sim_discovered_ps(const sim_t *s, int a, int b) { return s->discovered[a][b]; }
uint32_t sim_drops(const sim_t *s, int a, int b) { return s->drops[a][b]; }
uint32_t sim_errors(const sim_t *s, int node) { return s->errors[node]; }
void sim_set_echo(sim_t *s, bool echo) { s->echo = echo; }
void sim_reset_pair_stats(sim_t *s) { memset(s->pairs, 0, sizeof s->pairs); }
