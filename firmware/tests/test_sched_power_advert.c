#include "harness.h"
#include "locar/advert.h"
#include "locar/power.h"
#include "locar/sched.h"

static void round_robin_over_the_table(void **state)
{
    neighbor_table_t nt;
    nt_init(&nt);
    sched_t s;
    sched_init(&s);
    assert_int_equal(sched_pick(&s, &nt), -1);
    for (uint16_t id = 2; id <= 5; id++) {
        nt_on_advert(&nt, 1, id, -50, false, 0, -90, EVICT_WEAKEST, NULL);
        nt_find(&nt, id)->uwb_on = id != 5; /* 5 has its UWB radio off: never polled */
    }
    uint16_t order[6];
    for (int i = 0; i < 6; i++) order[i] = nt.entries[sched_pick(&s, &nt)].id;
    const uint16_t expect[6] = {2, 3, 4, 2, 3, 4};
    assert_memory_equal(order, expect, sizeof expect);
    /* the cursor follows the id, not the index, when the table changes under it */
    nt_remove(&nt, 2);
    assert_int_equal(nt.entries[sched_pick(&s, &nt)].id, 3);
    nt_remove(&nt, 3); /* last polled vanished: start over */
    assert_int_equal(nt.entries[sched_pick(&s, &nt)].id, 4);
    nt_find(&nt, 4)->uwb_on = false;
    assert_int_equal(sched_pick(&s, &nt), -1); /* only radio-off neighbours left */
}

static void backoff_grows_with_failures_and_resets(void **state)
{
    sched_t s;
    sched_init(&s);
    const uint32_t period = 100;
    uint32_t lo = UINT32_MAX, hi = 0;
    for (uint32_t r = 0; r < 5000; r++) {
        uint32_t d = sched_next_delay_us(&s, period, r * 2654435761u);
        if (d < lo) lo = d;
        if (d > hi) hi = d;
    }
    assert_true(lo >= 90000 && hi <= 110000); /* +-10 % jitter */
    uint32_t max_by_streak[SCHED_MAX_BACKOFF_EXP + 1] = {0};
    for (int k = 1; k <= SCHED_MAX_BACKOFF_EXP + 2; k++) {
        sched_on_result(&s, false);
        int streak = s.fail_streak;
        for (uint32_t r = 0; r < 5000; r++) {
            uint32_t d = sched_next_delay_us(&s, period, r * 2654435761u);
            if (d > max_by_streak[streak]) max_by_streak[streak] = d;
        }
    }
    assert_int_equal(s.fail_streak, SCHED_MAX_BACKOFF_EXP);
    for (int k = 1; k <= SCHED_MAX_BACKOFF_EXP; k++) {
        uint32_t window = (period * 1000 / 5 + 10000) << (k - 1);
        assert_true(max_by_streak[k] <= 110000 + window);
        assert_true(max_by_streak[k] > 90000 + window / 2); /* the window is actually used */
    }
    sched_on_result(&s, true);
    assert_int_equal(s.fail_streak, 0);
    assert_int_equal(s.failures, SCHED_MAX_BACKOFF_EXP + 2);
    assert_int_equal(s.successes, 1);
    uint32_t d = sched_defer_us(3);
    assert_true(d >= SCHED_EXCHANGE_US && d <= 4 * SCHED_EXCHANGE_US);
}

static void tuwb_table_is_monotonic(void **state)
{
    assert_true(TUWB_TABLE_LEN >= 2);
    for (uint8_t i = 1; i < TUWB_TABLE_LEN; i++) {
        assert_true(TUWB_TABLE[i].max_nodes > TUWB_TABLE[i - 1].max_nodes);
        assert_true(TUWB_TABLE[i].t_uwb_ms >= TUWB_TABLE[i - 1].t_uwb_ms);
    }
    assert_ptr_equal(tuwb_lookup(1), &TUWB_TABLE[0]);
    assert_ptr_equal(tuwb_lookup(255), &TUWB_TABLE[TUWB_TABLE_LEN - 1]);
    assert_true(TUWB_TABLE[TUWB_TABLE_LEN - 1].max_nodes >= 32);
}

static void power_accounting(void **state)
{
    power_t p;
    power_init(&p, PWR_OFF, 0);
    assert_int_equal(power_decide(false, false, false), PWR_OFF);
    assert_int_equal(power_decide(true, false, false), PWR_IDLE);
    assert_int_equal(power_decide(true, false, true), PWR_ACTIVE);
    assert_int_equal(power_decide(false, true, false), PWR_ACTIVE);
    assert_true(power_set(&p, PWR_IDLE, 1000000));
    assert_false(power_set(&p, PWR_IDLE, 1500000));
    assert_true(power_set(&p, PWR_ACTIVE, 11000000));
    assert_int_equal(power_time_in_us(&p, PWR_IDLE, 12000000), 10000000);
    assert_int_equal(power_time_in_us(&p, PWR_ACTIVE, 12000000), 1000000);
    /* 1 s off (10 mW) + 10 s idle (10 mW) + 1 s active (800 mW) = 910 mJ */
    assert_int_equal(power_energy_mj(&p, 12000000), 910);
    assert_string_equal(power_state_name(p.state), "active");
}

static void advert_round_trip_and_foreign_payloads(void **state)
{
    advert_t a = {.id = 0x0102, .flags = ADV_FLAG_WANTS_RANGING, .panid = 0xDECA}, b;
    uint8_t p[ADV_PAYLOAD_LEN];
    assert_int_equal(advert_build(&a, p, sizeof p), ADV_PAYLOAD_LEN);
    assert_true(advert_parse(p, sizeof p, &b));
    assert_int_equal(b.id, 0x0102);
    assert_int_equal(b.flags, ADV_FLAG_WANTS_RANGING);
    assert_int_equal(b.panid, 0xDECA);
    const uint8_t other[] = {0x02, 0x01, 0x06, 0x03, 0x03, 0xAA, 0xFE}; /* an Eddystone-like advert */
    assert_false(advert_parse(other, sizeof other, &b));
    const uint8_t truncated[] = {0x02, 0x01, 0x06, 0x0B, 0xFF, 0xFF};
    assert_false(advert_parse(truncated, sizeof truncated, &b));
    const uint8_t zero_len[] = {0x00, 0x01};
    assert_false(advert_parse(zero_len, sizeof zero_len, &b));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(round_robin_over_the_table),
        cmocka_unit_test(backoff_grows_with_failures_and_resets),
        cmocka_unit_test(tuwb_table_is_monotonic),
        cmocka_unit_test(power_accounting),
        cmocka_unit_test(advert_round_trip_and_foreign_payloads),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
