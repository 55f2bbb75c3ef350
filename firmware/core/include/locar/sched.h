/* Ranging scheduler: which neighbour to poll next and when.
 *
 * Every T_UWB (+-10 % jitter so nodes that booted together drift apart) the node polls the next
 * neighbour in table order, round robin. After a failed exchange the next attempt is delayed by a
 * binary exponential random backoff: uniform in [0, W * 2^(k-1)) with W = T_UWB/5 + 10 ms and k the
 * number of consecutive failures (capped at SCHED_MAX_BACKOFF_EXP). When the radio has overheard a
 * frame of someone else's exchange within SCHED_BUSY_WINDOW_US the attempt is deferred by a random
 * 1..4 exchange durations (virtual carrier sense) without counting as a failure. */
#ifndef LOCAR_SCHED_H
#define LOCAR_SCHED_H
#include <stdbool.h>
#include <stdint.h>

#include "locar/neighbors.h"

#define SCHED_MAX_BACKOFF_EXP 4
#define SCHED_EXCHANGE_US 6000u    /* poll+response+final+report on air incl. reply delays */
#define SCHED_BUSY_WINDOW_US 6000u

typedef struct {
    uint16_t last_peer;   /* id polled last (0 = none) */
    uint8_t fail_streak;
    uint32_t attempts, successes, failures, deferrals;
} sched_t;

void sched_init(sched_t *s);
/* index of the neighbour to poll next (round robin after last_peer), skipping neighbours whose UWB radio
 * is off (not woken yet: polling them would only fail and back off), or -1 when there is none */
int sched_pick(sched_t *s, const neighbor_table_t *nt);
void sched_on_result(sched_t *s, bool success);
/* delay until the next attempt, after a success (or first start) or a failure */
uint32_t sched_next_delay_us(const sched_t *s, uint32_t period_ms, uint32_t rnd);
uint32_t sched_defer_us(uint32_t rnd);

/* T_UWB lookup table: the period to use for a number of nodes in one collision domain. */
typedef struct {
    uint8_t max_nodes;
    uint16_t t_uwb_ms;
    uint32_t neighbor_rate_mhz; /* expected per-neighbour range rate at that density, milli-Hertz */
} tuwb_entry_t;
extern const tuwb_entry_t TUWB_TABLE[];
extern const uint8_t TUWB_TABLE_LEN;
const tuwb_entry_t *tuwb_lookup(uint8_t nodes);

#endif
