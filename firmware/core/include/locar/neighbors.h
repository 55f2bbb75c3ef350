/* Neighbour table: nodes heard over BLE above an RSSI threshold, up to NT_CAPACITY, kept ordered by
 * RSSI (strongest first, re-sorted by nt_sort). Entries not heard for the timeout are evicted by
 * nt_expire. When the table is full a new node is handled by the selected eviction scheme. */
#ifndef LOCAR_NEIGHBORS_H
#define LOCAR_NEIGHBORS_H
#include <stdbool.h>
#include <stdint.h>

#include "locar/settings.h"

#define NT_CAPACITY 32
#define NT_NO_RANGE INT32_MIN

typedef struct {
    uint16_t id;
    int8_t rssi;             /* smoothed dBm (exponential average, weight 1/4 on the new sample) */
    bool wants_ranging;      /* last advertisement's ranging wish flag */
    bool uwb_on;             /* last advertisement said its UWB radio is on (it can answer polls) */
    uint32_t last_seen_ms;   /* last advertisement */
    uint32_t added_ms;
    int32_t range_mm;        /* last accepted range, NT_NO_RANGE if none yet */
    uint32_t range_ms;       /* when range_mm was measured */
    uint32_t ranges_ok;
    uint32_t ranges_failed;
    bool updated;            /* range changed since the last report */
} neighbor_t;

typedef struct {
    neighbor_t entries[NT_CAPACITY];
    uint8_t count;
} neighbor_table_t;

typedef enum {
    NT_UPDATED = 0,     /* already known */
    NT_ADDED,
    NT_ADDED_EVICTED,   /* added after evicting *evicted_id (table was full) */
    NT_REJECTED_RSSI,   /* weaker than the threshold */
    NT_REJECTED_FULL,   /* full and the scheme kept the existing entries */
    NT_REJECTED_ID,     /* own id, 0 or broadcast */
} nt_result_t;

void nt_init(neighbor_table_t *nt);
nt_result_t nt_on_advert(neighbor_table_t *nt, uint16_t self_id, uint16_t id, int8_t rssi, bool wants_ranging,
                         uint32_t now_ms, int8_t rssi_threshold, evict_scheme_t scheme, uint16_t *evicted_id);
neighbor_t *nt_find(neighbor_table_t *nt, uint16_t id);
bool nt_remove(neighbor_table_t *nt, uint16_t id);
/* Evicts entries not heard for timeout_ms; calls on_evict for each. Returns how many were evicted. */
int nt_expire(neighbor_table_t *nt, uint32_t now_ms, uint32_t timeout_ms,
              void (*on_evict)(void *ctx, const neighbor_t *n), void *ctx);
/* Stable sort by RSSI, strongest first. */
void nt_sort(neighbor_table_t *nt);
bool nt_any_wants_ranging(const neighbor_table_t *nt);

#endif
