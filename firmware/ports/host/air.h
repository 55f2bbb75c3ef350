/* The simulated "air" shared by host nodes: positions, DW1000-like clocks (40-bit counters of
 * 15.65 ps ticks with per-node offset and crystal drift), time-of-flight delays, physical antenna
 * delays, UWB collisions and half-duplex losses, and BLE advertisement delivery with a log-distance
 * RSSI. Time is "air time" in picoseconds since the air started. Used by the in-process simulator
 * (simnet.c) and by the real-time air hub process (air_hub.c). */
#ifndef LOCAR_AIR_H
#define LOCAR_AIR_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define AIR_MAX_NODES 64
#define AIR_RING 8
#define AIR_PS_PER_US 1000000ull
#define AIR_NOW UINT64_MAX

typedef struct {
    uint64_t start_ps, end_ps;
    uint32_t tag;
    bool corrupted;
} air_reception_t;

typedef struct {
    uint16_t id;
    double pos[3];               /* metres */
    int64_t drift_ppb;           /* crystal offset, parts per billion */
    uint64_t clock_offset;       /* device ticks at air time 0 */
    uint16_t phys_tx_delay;      /* true antenna delays in device ticks */
    uint16_t phys_rx_delay;
    bool uwb_on, rx_on, scanning;
    air_reception_t rx[AIR_RING];
    uint8_t rx_next;
    uint64_t tx_start_ps[AIR_RING], tx_end_ps[AIR_RING];
    uint8_t tx_next;
    uint32_t tx_frames, rx_frames, rx_collisions, rx_missed;
} air_node_t;

typedef struct {
    double uwb_range_m;      /* no reception beyond */
    double ble_range_m;
    double uwb_drop;         /* independent loss probability per reception */
    double ble_drop;
    double range_noise_m;    /* standard deviation of extra per-reception path length (0 = noise-free) */
    uint64_t late_grace_ps;  /* delayed TX accepted this late (the real-time hub's OS jitter) */
} air_params_t;

typedef struct {
    air_node_t nodes[AIR_MAX_NODES];
    int count;
    air_params_t params;
    uint64_t rng;
    uint32_t next_tag;
} air_t;

typedef struct {
    int node;            /* receiver index */
    uint64_t deliver_ps; /* end of the frame at the receiver */
    uint64_t raw_rx;     /* receiver's 40-bit RX timestamp (uncompensated, like the DW1000 without delays) */
    uint8_t slot;
    uint32_t tag;
} air_delivery_t;

void air_init(air_t *air, const air_params_t *params, uint64_t seed);
air_params_t air_default_params(void);
int air_add_node(air_t *air, uint16_t id, const double pos[3], int64_t drift_ppb, uint64_t clock_offset);
/* 40-bit device time of node at air time t_ps */
uint64_t air_device_time(const air_t *air, int node, uint64_t t_ps);
uint64_t air_frame_duration_ps(size_t len);
double air_distance(const air_t *air, int a, int b);
/* Transmits len bytes from src now or at device time at (low 9 bits ignored). Fills the raw TX
 * timestamp and when TX completes; writes up to max deliveries. Returns their count, or -1 when
 * the delayed time is already past (beyond late_grace_ps). */
int air_uwb_transmit(air_t *air, int src, size_t len, uint64_t at, uint64_t now_ps, uint64_t *raw_tx,
                     uint64_t *txdone_ps, air_delivery_t *out, int max);
/* At delivery time: was the frame received intact (no collision, receiver listening, not sending)? */
bool air_delivery_ok(air_t *air, const air_delivery_t *d);
/* Receivers of a BLE advertisement sent now by src (scanning, in range, not dropped), with RSSI. */
int air_ble_receivers(air_t *air, int src, int *out, int8_t *rssi, int max);
int8_t air_ble_rssi(double distance_m);
double air_uniform(air_t *air);

#endif
