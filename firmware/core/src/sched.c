#include "locar/sched.h"

#include <string.h>

void sched_init(sched_t *s) { memset(s, 0, sizeof *s); }

int sched_pick(sched_t *s, const neighbor_table_t *nt)
{
    if (nt->count == 0) return -1;
    int start = 0;
    for (uint8_t i = 0; i < nt->count; i++) {
        if (nt->entries[i].id == s->last_peer) {
            start = (i + 1) % nt->count;
            break;
        }
    }
    for (uint8_t k = 0; k < nt->count; k++) {
        int next = (start + k) % nt->count;
        if (!nt->entries[next].uwb_on) continue;
        s->last_peer = nt->entries[next].id;
        s->attempts++;
        return next;
    }
    return -1;
}

void sched_on_result(sched_t *s, bool success)
{
    if (success) {
        s->successes++;
        s->fail_streak = 0;
    } else {
        s->failures++;
        if (s->fail_streak < SCHED_MAX_BACKOFF_EXP) s->fail_streak++;
    }
}

uint32_t sched_next_delay_us(const sched_t *s, uint32_t period_ms, uint32_t rnd)
{
    uint32_t period_us = period_ms * 1000u;
    uint32_t jitter_span = period_us / 5u + 1u; /* +-10 % */
    uint32_t delay = period_us - period_us / 10u + (rnd % jitter_span);
    if (s->fail_streak > 0) {
        uint32_t window = (period_us / 5u + 10000u) << (s->fail_streak - 1);
        delay += (rnd >> 8) % window;
    }
    return delay;
}

uint32_t sched_defer_us(uint32_t rnd) { return SCHED_EXCHANGE_US * (1u + rnd % 4u); }

const tuwb_entry_t *tuwb_lookup(uint8_t nodes)
{
    for (uint8_t i = 0; i < TUWB_TABLE_LEN; i++)
        if (nodes <= TUWB_TABLE[i].max_nodes) return &TUWB_TABLE[i];
    return &TUWB_TABLE[TUWB_TABLE_LEN - 1];
}
