#include "air.h"

#include <math.h>
#include <string.h>

#define MASK40 0xFFFFFFFFFFull
/* device ticks per picosecond = 128 * 499.2e6 / 1e12 = 39936 / 625000 */
#define TICK_NUM 39936
#define TICK_DEN 625000
#define C_AIR 299702547.0

static uint64_t rng_next(air_t *a)
{
    /* splitmix64: seeded, reproducible */
    uint64_t z = (a->rng += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

double air_uniform(air_t *a) { return (double)(rng_next(a) >> 11) / 9007199254740992.0; }

static double gaussian(air_t *a)
{
    double u1 = air_uniform(a), u2 = air_uniform(a);
    if (u1 < 1e-300) u1 = 1e-300;
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

air_params_t air_default_params(void)
{
    return (air_params_t){.uwb_range_m = 120.0, .ble_range_m = 100.0, .uwb_drop = 0.0, .ble_drop = 0.0,
                          .range_noise_m = 0.0, .late_grace_ps = 0};
}

void air_init(air_t *air, const air_params_t *params, uint64_t seed)
{
    memset(air, 0, sizeof *air);
    air->params = *params;
    air->rng = seed;
    air->next_tag = 1;
}

int air_add_node(air_t *air, uint16_t id, const double pos[3], int64_t drift_ppb, uint64_t clock_offset)
{
    if (air->count >= AIR_MAX_NODES) return -1;
    air_node_t *n = &air->nodes[air->count];
    memset(n, 0, sizeof *n);
    n->id = id;
    memcpy(n->pos, pos, sizeof n->pos);
    n->drift_ppb = drift_ppb;
    n->clock_offset = clock_offset & MASK40;
    n->phys_tx_delay = 16436;
    n->phys_rx_delay = 16436;
    return air->count++;
}

/* unwrapped device ticks at air time t_ps */
static unsigned __int128 ticks_full(const air_node_t *n, uint64_t t_ps)
{
    unsigned __int128 v = (unsigned __int128)t_ps * TICK_NUM * (unsigned __int128)(1000000000LL + n->drift_ppb);
    return v / ((unsigned __int128)TICK_DEN * 1000000000u) + n->clock_offset;
}

/* air time (ps) at which node's unwrapped counter reads ticks */
static uint64_t ps_at_ticks(const air_node_t *n, unsigned __int128 ticks)
{
    unsigned __int128 rel = ticks - n->clock_offset;
    unsigned __int128 v = rel * TICK_DEN * 1000000000u;
    unsigned __int128 d = (unsigned __int128)TICK_NUM * (unsigned __int128)(1000000000LL + n->drift_ppb);
    return (uint64_t)((v + d - 1) / d); /* round up: the counter has reached ticks at this time */
}

uint64_t air_device_time(const air_t *air, int node, uint64_t t_ps)
{
    return (uint64_t)(ticks_full(&air->nodes[node], t_ps) & MASK40);
}

uint64_t air_frame_duration_ps(size_t len)
{
    /* preamble 128 symbols + SFD ~ 140 us, then PHR + payload at 6.8 Mbps */
    return (140000ull + (uint64_t)len * 1176ull) * 1000ull; /* 1176 ns per byte at 6.8 Mbps */
}

double air_distance(const air_t *air, int a, int b)
{
    const double *p = air->nodes[a].pos, *q = air->nodes[b].pos;
    return sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) + (p[2] - q[2]) * (p[2] - q[2]));
}

static bool overlaps(uint64_t a0, uint64_t a1, uint64_t b0, uint64_t b1) { return a0 < b1 && b0 < a1; }

int air_uwb_transmit(air_t *air, int src, size_t len, uint64_t at, uint64_t now_ps, uint64_t *raw_tx,
                     uint64_t *txdone_ps, air_delivery_t *out, int max)
{
    air_node_t *s = &air->nodes[src];
    unsigned __int128 cur = ticks_full(s, now_ps);
    unsigned __int128 tx_ticks;
    if (at == AIR_NOW) {
        tx_ticks = cur;
    } else {
        uint64_t target = at & MASK40 & ~(uint64_t)0x1FF;
        uint64_t delta = (target - (uint64_t)(cur & MASK40)) & MASK40;
        if (delta >= (1ull << 39)) { /* in the past */
            uint64_t late_ticks = (1ull << 40) - delta;
            uint64_t late_ps = late_ticks * TICK_DEN / TICK_NUM;
            if (late_ps > air->params.late_grace_ps || cur - s->clock_offset < late_ticks) return -1;
            tx_ticks = cur - late_ticks;
        } else {
            tx_ticks = cur + delta;
        }
    }
    *raw_tx = (uint64_t)(tx_ticks & MASK40);
    uint64_t t_tx = ps_at_ticks(s, tx_ticks);
    uint64_t dur = air_frame_duration_ps(len);
    *txdone_ps = t_tx + dur;
    s->tx_start_ps[s->tx_next] = t_tx;
    s->tx_end_ps[s->tx_next] = t_tx + dur;
    s->tx_next = (uint8_t)((s->tx_next + 1) % AIR_RING);
    s->tx_frames++;
    /* the RMARKER leaves the antenna phys_tx_delay after the digital timestamp */
    double emit_ps = (double)t_tx + (double)s->phys_tx_delay * TICK_DEN / TICK_NUM;
    int count = 0;
    for (int j = 0; j < air->count; j++) {
        if (j == src) continue;
        air_node_t *r = &air->nodes[j];
        double d = air_distance(air, src, j);
        if (d > air->params.uwb_range_m || !r->uwb_on) continue;
        if (air->params.range_noise_m > 0) d += air->params.range_noise_m * gaussian(air);
        double arrive = emit_ps + d / C_AIR * 1e12;
        uint64_t arrive_ps = (uint64_t)llround(arrive);
        air_reception_t *rec = &r->rx[r->rx_next];
        uint8_t slot = r->rx_next;
        r->rx_next = (uint8_t)((r->rx_next + 1) % AIR_RING);
        *rec = (air_reception_t){.start_ps = arrive_ps, .end_ps = arrive_ps + dur, .tag = air->next_tag++};
        for (int k = 0; k < AIR_RING; k++) {
            air_reception_t *o = &r->rx[k];
            if (k == slot || o->tag == 0) continue;
            if (overlaps(o->start_ps, o->end_ps, rec->start_ps, rec->end_ps)) {
                o->corrupted = true;
                rec->corrupted = true;
            }
        }
        if (air->params.uwb_drop > 0 && air_uniform(air) < air->params.uwb_drop) rec->corrupted = true;
        /* receiver timestamp: its counter when the RMARKER reaches the chip, phys_rx_delay after the antenna */
        double chip_ps = arrive + (double)r->phys_rx_delay * TICK_DEN / TICK_NUM;
        uint64_t raw = air_device_time(air, j, (uint64_t)llround(chip_ps));
        if (count < max)
            out[count++] = (air_delivery_t){.node = j, .deliver_ps = arrive_ps + dur, .raw_rx = raw, .slot = slot,
                                            .tag = rec->tag};
    }
    return count;
}

bool air_delivery_ok(air_t *air, const air_delivery_t *d)
{
    air_node_t *r = &air->nodes[d->node];
    air_reception_t *rec = &r->rx[d->slot];
    if (rec->tag != d->tag) { /* overwritten by 8 later frames: treat as lost in the pile-up */
        r->rx_collisions++;
        return false;
    }
    if (!r->uwb_on || !r->rx_on) {
        r->rx_missed++;
        return false;
    }
    if (rec->corrupted) {
        r->rx_collisions++;
        return false;
    }
    for (int k = 0; k < AIR_RING; k++) {
        if (overlaps(r->tx_start_ps[k], r->tx_end_ps[k], rec->start_ps, rec->end_ps)) { /* half duplex */
            r->rx_missed++;
            return false;
        }
    }
    r->rx_frames++;
    return true;
}

int8_t air_ble_rssi(double distance_m)
{
    if (distance_m < 0.1) distance_m = 0.1;
    double rssi = -59.0 - 20.0 * log10(distance_m); /* -59 dBm at 1 m, free-space slope */
    if (rssi < -127) rssi = -127;
    return (int8_t)lround(rssi);
}

int air_ble_receivers(air_t *air, int src, int *out, int8_t *rssi, int max)
{
    int count = 0;
    for (int j = 0; j < air->count && count < max; j++) {
        if (j == src || !air->nodes[j].scanning) continue;
        double d = air_distance(air, src, j);
        if (d > air->params.ble_range_m) continue;
        if (air->params.ble_drop > 0 && air_uniform(air) < air->params.ble_drop) continue;
        out[count] = j;
        rssi[count] = air_ble_rssi(d);
        count++;
    }
    return count;
}
