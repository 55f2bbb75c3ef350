#include "locar/neighbors.h"

#include <string.h>

void nt_init(neighbor_table_t *nt) { memset(nt, 0, sizeof *nt); }

neighbor_t *nt_find(neighbor_table_t *nt, uint16_t id)
{
    for (uint8_t i = 0; i < nt->count; i++)
        if (nt->entries[i].id == id) return &nt->entries[i];
    return NULL;
}

static void remove_at(neighbor_table_t *nt, uint8_t index)
{
    memmove(&nt->entries[index], &nt->entries[index + 1], (size_t)(nt->count - index - 1) * sizeof(neighbor_t));
    nt->count--;
}

bool nt_remove(neighbor_table_t *nt, uint16_t id)
{
    for (uint8_t i = 0; i < nt->count; i++) {
        if (nt->entries[i].id == id) {
            remove_at(nt, i);
            return true;
        }
    }
    return false;
}

static int victim_index(const neighbor_table_t *nt, evict_scheme_t scheme, int8_t new_rssi)
{
    int victim = -1;
    for (uint8_t i = 0; i < nt->count; i++) {
        const neighbor_t *n = &nt->entries[i];
        if (victim < 0) victim = i;
        else if (scheme == EVICT_WEAKEST && n->rssi < nt->entries[victim].rssi) victim = i;
        else if (scheme == EVICT_OLDEST && (int32_t)(n->last_seen_ms - nt->entries[victim].last_seen_ms) < 0) victim = i;
    }
    /* the weakest scheme only replaces a neighbour that is weaker than the newcomer */
    if (scheme == EVICT_WEAKEST && victim >= 0 && nt->entries[victim].rssi >= new_rssi) return -1;
    if (scheme == EVICT_NONE) return -1;
    return victim;
}

nt_result_t nt_on_advert(neighbor_table_t *nt, uint16_t self_id, uint16_t id, int8_t rssi, bool wants_ranging,
                         uint32_t now_ms, int8_t rssi_threshold, evict_scheme_t scheme, uint16_t *evicted_id)
{
    if (id == self_id || id == 0 || id == 0xFFFF) return NT_REJECTED_ID;
    neighbor_t *n = nt_find(nt, id);
    if (n) {
        /* known neighbours are refreshed even when a fade dips below the threshold, so one weak packet
         * does not make a neighbour flap */
        n->rssi = (int8_t)((3 * (int)n->rssi + (int)rssi) / 4);
        n->wants_ranging = wants_ranging;
        n->last_seen_ms = now_ms;
        return NT_UPDATED;
    }
    if (rssi < rssi_threshold) return NT_REJECTED_RSSI;
    nt_result_t result = NT_ADDED;
    if (nt->count >= NT_CAPACITY) {
        int victim = victim_index(nt, scheme, rssi);
        if (victim < 0) return NT_REJECTED_FULL;
        if (evicted_id) *evicted_id = nt->entries[victim].id;
        remove_at(nt, (uint8_t)victim);
        result = NT_ADDED_EVICTED;
    }
    n = &nt->entries[nt->count++];
    memset(n, 0, sizeof *n);
    n->id = id;
    n->rssi = rssi;
    n->wants_ranging = wants_ranging;
    n->last_seen_ms = now_ms;
    n->added_ms = now_ms;
    n->range_mm = NT_NO_RANGE;
    return result;
}

int nt_expire(neighbor_table_t *nt, uint32_t now_ms, uint32_t timeout_ms,
              void (*on_evict)(void *ctx, const neighbor_t *n), void *ctx)
{
    int evicted = 0;
    for (int i = (int)nt->count - 1; i >= 0; i--) {
        neighbor_t *n = &nt->entries[i];
        if ((uint32_t)(now_ms - n->last_seen_ms) > timeout_ms) {
            if (on_evict) on_evict(ctx, n);
            remove_at(nt, (uint8_t)i);
            evicted++;
        }
    }
    return evicted;
}

void nt_sort(neighbor_table_t *nt)
{
    /* insertion sort: stable, in place, at most 32 entries */
    for (uint8_t i = 1; i < nt->count; i++) {
        neighbor_t key = nt->entries[i];
        int j = i - 1;
        while (j >= 0 && nt->entries[j].rssi < key.rssi) {
            nt->entries[j + 1] = nt->entries[j];
            j--;
        }
        nt->entries[j + 1] = key;
    }
}

bool nt_any_wants_ranging(const neighbor_table_t *nt)
{
    for (uint8_t i = 0; i < nt->count; i++)
        if (nt->entries[i].wants_ranging) return true;
    return false;
}
