/* Multi-node host simulation: whole nodes (the real core) over the simulated air, in simulated time.
 * Run one scenario with `test_sim <name>` (ctest registers each), or all without an argument. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "harness.h"
#include "simnet.h"

#define S(x) ((uint64_t)((x) * 1e12))

static sim_t *make(int n, const double (*pos)[3], uint8_t bootmode, uint16_t rate, uint64_t seed)
{
    sim_node_cfg_t cfg[SIM_MAX_NODES];
    memset(cfg, 0, sizeof cfg);
    for (int i = 0; i < n; i++) {
        cfg[i].id = (uint16_t)(100 + i);
        memcpy(cfg[i].pos, pos[i], sizeof cfg[i].pos);
        cfg[i].drift_ppb = (int64_t)((i * 7919) % 21 - 10) * 1000; /* -10..+10 ppm */
        cfg[i].bootmode = bootmode;
        cfg[i].rate_ms = rate;
        cfg[i].boot_ps = S(0.013 * i);
    }
    air_params_t p = air_default_params();
    return sim_create(&p, cfg, n, seed);
}

static void grid(int n, double spacing, double (*pos)[3])
{
    int side = (int)ceil(sqrt((double)n));
    for (int i = 0; i < n; i++) {
        pos[i][0] = spacing * (i % side);
        pos[i][1] = 0.3 * (i % 2);
        pos[i][2] = spacing * (i / side);
    }
}

static void five_nodes_discover_within_2s_and_range_within_10cm(void **state)
{
    const double pos[5][3] = {{0, 0, 0}, {4.2, 0.5, 1.0}, {1.0, 1.7, 7.3}, {8.8, 0.0, 2.5}, {3.1, 1.2, 4.4}};
    sim_t *s = make(5, pos, BOOTMODE_BLE_UWB, 100, 11);
    sim_run_until(s, S(2.0));
    for (int a = 0; a < 5; a++)
        for (int b = 0; b < 5; b++) {
            if (a == b) continue;
            uint64_t t = sim_discovered_ps(s, a, b);
            assert_true(t > 0);
            assert_true(t <= S(2.0));
        }
    sim_run_until(s, S(6.0));
    for (int a = 0; a < 5; a++)
        for (int b = 0; b < 5; b++) {
            if (a == b) continue;
            const sim_pair_t *p = sim_pair(s, a, b);
            assert_true(p->count >= 10);
            if (p->max_abs_err >= 0.1) fail_msg("pair %d-%d max error %.3f m", a, b, p->max_abs_err);
        }
    /* the neighbour listing shows the measured distance */
    const char *r = sim_command(s, 0, "AT+NEIGHBORS");
    assert_non_null(strstr(r, "+NEIGHBORS:4\r\n"));
    assert_non_null(strstr(r, "+NEIGHBOR:101,"));
    assert_non_null(strstr(r, "OK\r\n"));
    sim_destroy(s);
}

static void silent_neighbour_is_evicted_after_the_timeout(void **state)
{
    double pos[4][3];
    grid(4, 3.0, pos);
    sim_t *s = make(4, pos, BOOTMODE_BLE_UWB, 100, 12);
    sim_run_until(s, S(0.1));
    for (int i = 0; i < 4; i++) assert_string_equal(sim_command(s, i, "AT+TIMEOUT 2000"), "OK\r\n");
    sim_run_until(s, S(3.0));
    for (int i = 1; i < 4; i++) assert_non_null(nt_find(&sim_node(s, i)->nt, 100));
    assert_string_equal(sim_command(s, 0, "AT+STOPBLE"), "OK\r\n");
    sim_run_until(s, S(4.9)); /* 1.9 s of silence: still listed */
    for (int i = 1; i < 4; i++) {
        assert_non_null(nt_find(&sim_node(s, i)->nt, 100));
        assert_int_equal(sim_drops(s, i, 0), 0);
    }
    sim_run_until(s, S(6.3)); /* timeout + housekeeping period + one advert interval */
    for (int i = 1; i < 4; i++) {
        assert_null(nt_find(&sim_node(s, i)->nt, 100));
        assert_int_equal(sim_drops(s, i, 0), 1);
        assert_non_null(nt_find(&sim_node(s, i)->nt, (uint16_t)(100 + (i % 3) + 1)));
    }
    /* the others keep ranging among themselves */
    sim_reset_pair_stats(s);
    sim_run_until(s, S(8.0));
    assert_true(sim_pair(s, 1, 2)->count > 5);
    assert_int_equal(sim_pair(s, 1, 0)->count, 0);
    sim_destroy(s);
}

static void ten_nodes_rate_matches_the_tuwb_table(void **state)
{
    const tuwb_entry_t *e = tuwb_lookup(10);
    assert_int_equal(e->max_nodes, 10);
    double pos[10][3];
    grid(10, 3.0, pos);
    sim_t *s = make(10, pos, BOOTMODE_BLE_UWB, e->t_uwb_ms, 99); /* another seed than the table run */
    sim_run_until(s, S(3.0));
    sim_reset_pair_stats(s);
    uint32_t polls0 = 0, ok0 = 0;
    for (int i = 0; i < 10; i++) {
        polls0 += sim_node(s, i)->stats.polls;
        ok0 += sim_node(s, i)->stats.ranges_initiator;
    }
    const double seconds = 10.0;
    sim_run_until(s, S(3.0 + seconds));
    double sum = 0, min_rate = 1e9, max_err = 0;
    uint32_t polls = 0, ok = 0;
    for (int a = 0; a < 10; a++) {
        polls += sim_node(s, a)->stats.polls;
        ok += sim_node(s, a)->stats.ranges_initiator;
        for (int b = 0; b < 10; b++) {
            if (a == b) continue;
            double r = sim_pair(s, a, b)->count / seconds;
            sum += r;
            if (r < min_rate) min_rate = r;
            if (sim_pair(s, a, b)->max_abs_err > max_err) max_err = sim_pair(s, a, b)->max_abs_err;
        }
    }
    double mean = sum / 90.0, expect = e->neighbor_rate_mhz / 1000.0;
    double success = (double)(ok - ok0) / (double)(polls - polls0);
    printf("10 nodes, T_UWB %u ms: per-neighbour %.3f Hz (table %.3f), min pair %.3f Hz, success %.3f, max err %.4f m\n",
           e->t_uwb_ms, mean, expect, min_rate, success, max_err);
    assert_true(fabs(mean - expect) <= 0.15 * expect);
    assert_true(min_rate >= 0.5 * expect); /* round robin: nobody starves */
    assert_true(success >= 0.85);
    assert_true(max_err < 0.1); /* collisions lose exchanges but never produce a wrong range */
    sim_destroy(s);
}

static void rate_auto_picks_the_period_of_the_table(void **state)
{
    double pos[16][3];
    grid(16, 3.0, pos);
    sim_t *s = make(16, pos, BOOTMODE_BLE_UWB, RATE_AUTO, 41);
    sim_run_until(s, S(3.0));
    const tuwb_entry_t *e = tuwb_lookup(16);
    for (int i = 0; i < 16; i++) assert_int_equal(locar_node_period_ms(sim_node(s, i)), e->t_uwb_ms);
    assert_non_null(strstr(sim_command(s, 0, "AT+RATE"), "+RATE:AUTO,150\r\n"));
    sim_reset_pair_stats(s);
    sim_run_until(s, S(13.0));
    double sum = 0;
    for (int a = 0; a < 16; a++)
        for (int b = 0; b < 16; b++)
            if (a != b) sum += sim_pair(s, a, b)->count / 10.0;
    double mean = sum / (16 * 15), expect = e->neighbor_rate_mhz / 1000.0;
    printf("16 nodes, RATE AUTO (%u ms): per-neighbour %.3f Hz (table %.3f)\n", e->t_uwb_ms, mean, expect);
    assert_true(fabs(mean - expect) <= 0.15 * expect);
    sim_destroy(s);
}

static void collision_heavy_network_keeps_ranging_without_outliers(void **state)
{
    double pos[12][3];
    grid(12, 2.0, pos);
    sim_t *s = make(12, pos, BOOTMODE_BLE_UWB, 20, 5); /* far below the table's 80 ms for 12 nodes */
    sim_run_until(s, S(8.0));
    uint32_t polls = 0, ok = 0, pairs_with_ranges = 0;
    double max_err = 0;
    for (int a = 0; a < 12; a++) {
        polls += sim_node(s, a)->stats.polls;
        ok += sim_node(s, a)->stats.ranges_initiator;
        for (int b = 0; b < 12; b++) {
            if (a == b) continue;
            pairs_with_ranges += sim_pair(s, a, b)->count > 0;
            if (sim_pair(s, a, b)->max_abs_err > max_err) max_err = sim_pair(s, a, b)->max_abs_err;
        }
    }
    printf("12 nodes at 20 ms: success %.3f, pairs with ranges %u/132, max err %.4f m\n", (double)ok / polls,
           pairs_with_ranges, max_err);
    assert_int_equal(pairs_with_ranges, 132);
    assert_true((double)ok / polls > 0.4);
    assert_true(max_err < 0.1);
    sim_destroy(s);
}

static void ranging_wish_wakes_idle_neighbours_and_they_fall_back_to_idle(void **state)
{
    double pos[4][3];
    grid(4, 4.0, pos);
    sim_t *s = make(4, pos, BOOTMODE_BLE, 100, 21);
    sim_run_until(s, S(0.1));
    for (int i = 0; i < 4; i++) assert_string_equal(sim_command(s, i, "AT+TIMEOUT 3000"), "OK\r\n");
    sim_run_until(s, S(5.0));
    for (int i = 0; i < 4; i++) {
        assert_int_equal(sim_node(s, i)->power.state, PWR_IDLE);
        assert_false(sim_air(s)->nodes[i].uwb_on);
        assert_int_equal(sim_node(s, i)->stats.polls, 0);
    }
    /* idle scanning is duty cycled, yet the idle nodes still find each other */
    assert_true(sim_discovered_ps(s, 1, 2) > 0);
    assert_string_equal(sim_command(s, 0, "AT+STARTUWB"), "OK\r\n");
    uint64_t t0 = sim_now_ps(s);
    sim_run_until(s, t0 + S(2.0));
    for (int i = 1; i < 4; i++) {
        assert_int_equal(sim_node(s, i)->power.state, PWR_ACTIVE);
        assert_true(sim_air(s)->nodes[i].uwb_on);
        assert_int_equal(sim_node(s, i)->stats.polls, 0); /* woken nodes answer, they do not poll */
    }
    sim_run_until(s, t0 + S(4.0));
    for (int i = 1; i < 4; i++) assert_true(sim_pair(s, i, 0)->count > 3); /* responders report too */
    /* a woken node that now wants ranging itself starts polling */
    assert_string_equal(sim_command(s, 3, "AT+STARTUWB"), "OK\r\n");
    sim_run_until(s, t0 + S(5.0));
    assert_true(sim_node(s, 3)->stats.polls > 3);
    assert_string_equal(sim_command(s, 3, "AT+STOPUWB"), "OK\r\n");
    t0 = sim_now_ps(s);
    assert_string_equal(sim_command(s, 0, "AT+STOPUWB"), "OK\r\n");
    t0 = sim_now_ps(s);
    sim_run_until(s, t0 + S(2.5)); /* within the 3 s wake timeout: still active */
    assert_int_equal(sim_node(s, 1)->power.state, PWR_ACTIVE);
    sim_run_until(s, t0 + S(4.5));
    for (int i = 0; i < 4; i++) assert_int_equal(sim_node(s, i)->power.state, PWR_IDLE);
    /* energy estimate: time in each state at 10 mW idle / 800 mW active */
    const char *st = sim_command(s, 1, "AT+STATUS");
    unsigned long t_idle, t_active, energy;
    const char *p = strstr(st, "t_idle_ms=");
    assert_non_null(p);
    assert_int_equal(sscanf(p, "t_idle_ms=%lu,t_active_ms=%lu,energy_mj=%lu", &t_idle, &t_active, &energy), 3);
    printf("node 101: idle %lu ms, active %lu ms, energy %lu mJ\n", t_idle, t_active, energy);
    /* awake from its wake-up (< 2 s after node 100's STARTUWB at 5 s) until 3..4 s after the last wish
     * (node 100's STOPUWB at ~10 s): between ~6 and ~9.5 s */
    assert_true(t_active > 6000 && t_active < 9500);
    assert_true(labs((long)energy - (long)((t_idle * 10 + t_active * 800) / 1000)) <= 2);
    sim_destroy(s);
}

static void reboot_is_announced_and_the_network_recovers(void **state)
{
    double pos[3][3];
    grid(3, 5.0, pos);
    sim_t *s = make(3, pos, BOOTMODE_BLE_UWB, 100, 31);
    sim_run_until(s, S(2.0));
    const char *r = sim_command(s, 2, "AT+REBOOT");
    assert_non_null(strstr(r, "OK\r\n"));
    assert_non_null(strstr(r, "+BOOT:1,2000,102,0.1.0,software,loaded\r\n"));
    sim_reset_pair_stats(s);
    sim_run_until(s, S(5.0));
    assert_true(sim_pair(s, 2, 0)->count > 5);
    assert_true(sim_pair(s, 0, 2)->count > 5);
    assert_true(sim_pair(s, 2, 1)->max_abs_err < 0.1);
    sim_destroy(s);
}

static void calibrate_removes_the_antenna_delay_offset(void **state)
{
    const double pos[2][3] = {{0, 0, 0}, {5, 0, 0}};
    sim_t *s = make(2, pos, BOOTMODE_BLE_UWB, 100, 51);
    for (int i = 0; i < 2; i++) { /* boards whose true antenna delay is 32 units above the default */
        sim_air(s)->nodes[i].phys_tx_delay = 16436 + 32;
        sim_air(s)->nodes[i].phys_rx_delay = 16436 + 32;
    }
    sim_run_until(s, S(3.0));
    const sim_pair_t *p = sim_pair(s, 0, 1);
    double bias = p->sum_err / p->count;
    /* 4 x 32 units over the two-way path: 64 units of one-way flight = 0.300 m */
    double expect = 64 * DW_TIME_UNIT_S * SPEED_OF_LIGHT_AIR;
    printf("uncalibrated: bias %.3f m (expected %.3f)\n", bias, expect);
    assert_true(fabs(bias - expect) < 0.01);
    for (int i = 0; i < 2; i++) assert_string_equal(sim_command(s, i, "AT+CALIBRATE 16468"), "OK\r\n");
    sim_reset_pair_stats(s);
    sim_run_until(s, S(6.0));
    p = sim_pair(s, 0, 1);
    printf("calibrated: bias %.4f m, max |error| %.4f m\n", p->sum_err / p->count, p->max_abs_err);
    assert_true(p->count > 10 && p->max_abs_err < 0.01);
    /* an absurd calibration makes every result impossible: rejected at the source, reported once a second */
    const char *r = sim_command(s, 1, "AT+CALIBRATE 30000");
    assert_string_equal(r, "OK\r\n");
    sim_run_until(s, S(6.3)); /* ranges measured before the change are still being reported for 100 ms */
    sim_reset_pair_stats(s);
    uint32_t rejected0 = sim_node(s, 1)->stats.rejected;
    sim_run_until(s, S(8.0));
    assert_int_equal(sim_pair(s, 0, 1)->count + sim_pair(s, 1, 0)->count, 0);
    printf("after AT+CALIBRATE 30000: rejected %u (node 1), %u (node 0), failures %u/%u\n",
           sim_node(s, 1)->stats.rejected - rejected0, sim_node(s, 0)->stats.rejected, sim_node(s, 0)->stats.failures,
           sim_node(s, 1)->stats.failures);
    assert_true(sim_node(s, 1)->stats.rejected - rejected0 + sim_node(s, 0)->stats.rejected > 10);
    /* the failures back off exponentially, and node 101 says why, rate-limited to once a second */
    assert_true(sim_node(s, 0)->stats.failures > 5);
    assert_true(sim_errors(s, 1) >= 1 && sim_errors(s, 1) <= 3);
    r = sim_command(s, 1, "AT+STATUS");
    assert_non_null(strstr(r, "rejected="));
    sim_destroy(s);
}

static void lossy_noisy_air_still_discovers_and_ranges(void **state)
{
    const double pos[5][3] = {{0, 0, 0}, {4.2, 0.5, 1.0}, {1.0, 1.7, 7.3}, {8.8, 0.0, 2.5}, {3.1, 1.2, 4.4}};
    sim_node_cfg_t cfg[5];
    memset(cfg, 0, sizeof cfg);
    for (int i = 0; i < 5; i++) {
        cfg[i] = (sim_node_cfg_t){.id = (uint16_t)(100 + i), .bootmode = BOOTMODE_BLE_UWB, .rate_ms = 100,
                                  .drift_ppb = (i - 2) * 5000, .boot_ps = S(0.01 * i)};
        memcpy(cfg[i].pos, pos[i], sizeof pos[i]);
    }
    air_params_t p = air_default_params();
    p.ble_drop = 0.3;       /* 30 % of adverts lost */
    p.uwb_drop = 0.05;      /* 5 % of UWB frames lost: an exchange has 4, so ~19 % of exchanges fail */
    p.range_noise_m = 0.05; /* 5 cm path noise per reception */
    sim_t *s = sim_create(&p, cfg, 5, 61);
    sim_run_until(s, S(3.0));
    for (int a = 0; a < 5; a++)
        for (int b = 0; b < 5; b++)
            if (a != b) assert_true(sim_discovered_ps(s, a, b) > 0);
    sim_reset_pair_stats(s);
    sim_run_until(s, S(13.0));
    double worst_bias = 0, rate_sum = 0;
    for (int a = 0; a < 5; a++)
        for (int b = 0; b < 5; b++) {
            if (a == b) continue;
            const sim_pair_t *pr = sim_pair(s, a, b);
            assert_true(pr->count > 10);
            double bias = fabs(pr->sum_err / pr->count);
            if (bias > worst_bias) worst_bias = bias;
            rate_sum += pr->count / 10.0;
            assert_true(pr->max_abs_err < 0.5); /* noise, never a gross outlier */
        }
    printf("lossy air: per-neighbour %.2f Hz, worst pair bias %.4f m\n", rate_sum / 20, worst_bias);
    assert_true(worst_bias < 0.03); /* noise averages out: no systematic error */
    sim_destroy(s);
}

static void full_table_keeps_the_32_strongest(void **state)
{
    enum { N = 36 };
    double pos[N][3];
    for (int i = 0; i < N; i++) { /* a line 1 m apart: node 0 hears the others at 1..35 m */
        pos[i][0] = (double)i;
        pos[i][1] = 0;
        pos[i][2] = 0;
    }
    sim_t *s = make(N, pos, BOOTMODE_BLE, 100, 71);
    sim_run_until(s, S(0.02 * N + 0.1));
    for (int i = 0; i < N; i++) assert_string_equal(sim_command(s, i, "AT+RSSI -100"), "OK\r\n");
    sim_run_until(s, S(8.0));
    locar_node_t *n0 = sim_node(s, 0);
    assert_int_equal(n0->nt.count, NT_CAPACITY);
    /* EVICT 0 (weakest): the farthest neighbours are the ones left out */
    for (int j = 1; j <= NT_CAPACITY - 2; j++) assert_non_null(nt_find(&n0->nt, (uint16_t)(100 + j)));
    int far_missing = 0;
    for (int j = NT_CAPACITY + 1; j < N; j++) far_missing += nt_find(&n0->nt, (uint16_t)(100 + j)) == NULL;
    printf("node 100: %u neighbours, %d of the %d farthest left out\n", n0->nt.count, far_missing, N - 1 - NT_CAPACITY);
    assert_true(far_missing >= 2);
    sim_destroy(s);
}

static void ss_twr_mode_also_ranges_with_matched_clocks(void **state)
{
    double pos[2][3] = {{0, 0, 0}, {6, 0, 0}};
    sim_node_cfg_t cfg[2] = {{.id = 1, .bootmode = 2, .rate_ms = 100}, {.id = 2, .bootmode = 2, .rate_ms = 100}};
    memcpy(cfg[0].pos, pos[0], sizeof pos[0]);
    memcpy(cfg[1].pos, pos[1], sizeof pos[1]);
    air_params_t p = air_default_params();
    sim_t *s = sim_create(&p, cfg, 2, 3);
    sim_run_until(s, S(0.01));
    assert_string_equal(sim_command(s, 0, "AT+TWRMODE 0"), "OK\r\n");
    assert_string_equal(sim_command(s, 1, "AT+TWRMODE 0"), "OK\r\n");
    sim_run_until(s, S(3.0));
    assert_true(sim_pair(s, 0, 1)->count > 10);
    assert_true(sim_pair(s, 0, 1)->max_abs_err < 0.1); /* no drift: SS-TWR is exact too */
    sim_destroy(s);
}

int main(int argc, char **argv)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(five_nodes_discover_within_2s_and_range_within_10cm),
        cmocka_unit_test(silent_neighbour_is_evicted_after_the_timeout),
        cmocka_unit_test(ten_nodes_rate_matches_the_tuwb_table),
        cmocka_unit_test(collision_heavy_network_keeps_ranging_without_outliers),
        cmocka_unit_test(rate_auto_picks_the_period_of_the_table),
        cmocka_unit_test(ranging_wish_wakes_idle_neighbours_and_they_fall_back_to_idle),
        cmocka_unit_test(reboot_is_announced_and_the_network_recovers),
        cmocka_unit_test(ss_twr_mode_also_ranges_with_matched_clocks),
        cmocka_unit_test(calibrate_removes_the_antenna_delay_offset),
        cmocka_unit_test(lossy_noisy_air_still_discovers_and_ranges),
        cmocka_unit_test(full_table_keeps_the_32_strongest),
    };
    if (argc > 1) cmocka_set_test_filter(argv[1]);
    return cmocka_run_group_tests(tests, NULL, NULL);
}
