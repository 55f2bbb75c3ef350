#include <math.h>
#include <string.h>

#include "harness.h"
#include "locar/twr.h"

static void frames_round_trip(void **state)
{
    twr_msg_t m = {.seq = 7, .panid = 0xDECA, .dst = 0x1234, .src = 0x0042, .function = TWR_FC_FINAL,
                   .t1 = 0xFFFFFFFFF0ull, .t2 = 0x0000000010ull, .t3 = 0x123456789Aull};
    uint8_t buf[TWR_FRAME_MAX];
    size_t n = twr_encode(&m, buf, sizeof buf);
    assert_int_equal(n, TWR_HEADER_SIZE + 15 + 2);
    const uint8_t head[] = {0x41, 0x88, 7, 0xCA, 0xDE, 0x34, 0x12, 0x42, 0x00, TWR_FC_FINAL};
    assert_memory_equal(buf, head, sizeof head);
    twr_msg_t d;
    assert_int_equal(twr_decode(buf, n, &d), TWR_DECODE_OK);
    assert_int_equal(d.t1, m.t1);
    assert_int_equal(d.t2, m.t2);
    assert_int_equal(d.t3, m.t3);
    assert_int_equal(d.src, 0x42);
    buf[12] ^= 1;
    assert_int_equal(twr_decode(buf, n, &d), TWR_DECODE_FCS);
    assert_int_equal(twr_decode(buf, 5, &d), TWR_DECODE_SHORT);

    twr_msg_t poll = {.seq = 1, .panid = 1, .dst = 2, .src = 3, .function = TWR_FC_POLL, .mode = 1};
    n = twr_encode(&poll, buf, sizeof buf);
    assert_int_equal(twr_decode(buf, n, &d), TWR_DECODE_OK);
    assert_int_equal(d.mode, 1);
    twr_msg_t rep = {.function = TWR_FC_REPORT, .distance_mm = -1234};
    n = twr_encode(&rep, buf, sizeof buf);
    assert_int_equal(twr_decode(buf, n, &d), TWR_DECODE_OK);
    assert_int_equal(d.distance_mm, -1234);
    twr_msg_t resp = {.function = TWR_FC_RESPONSE, .has_times = true, .t1 = 5, .t2 = 6};
    n = twr_encode(&resp, buf, sizeof buf);
    assert_int_equal(twr_decode(buf, n, &d), TWR_DECODE_OK);
    assert_true(d.has_times);
    assert_int_equal(d.t2, 6);
    twr_msg_t bad = {.function = 0x55};
    assert_int_equal(twr_encode(&bad, buf, sizeof buf), 0);
    assert_int_equal(twr_encode(&m, buf, 10), 0);
}

/* Builds the six timestamps of an exchange at true distance d with clock drifts (ppm) and start times
 * near the 40-bit wrap, as the DW1000s would see them. */
static twr_ds_times_t exchange(double d, double ppm_a, double ppm_b, uint64_t start_a, uint64_t start_b)
{
    const double tick = DW_TIME_UNIT_S;
    double tof = d / SPEED_OF_LIGHT_AIR;
    double reply = 1500e-6;
    double t_poll = 0, t_resp = t_poll + tof + reply, t_final = t_resp + tof + reply;
    twr_ds_times_t t;
    t.poll_tx = (start_a + (uint64_t)llround(t_poll * (1 + ppm_a * 1e-6) / tick)) & DW_TIME_MASK;
    t.resp_rx = (start_a + (uint64_t)llround((t_resp + tof) * (1 + ppm_a * 1e-6) / tick)) & DW_TIME_MASK;
    t.final_tx = (start_a + (uint64_t)llround(t_final * (1 + ppm_a * 1e-6) / tick)) & DW_TIME_MASK;
    t.poll_rx = (start_b + (uint64_t)llround((t_poll + tof) * (1 + ppm_b * 1e-6) / tick)) & DW_TIME_MASK;
    t.resp_tx = (start_b + (uint64_t)llround(t_resp * (1 + ppm_b * 1e-6) / tick)) & DW_TIME_MASK;
    t.final_rx = (start_b + (uint64_t)llround((t_final + tof) * (1 + ppm_b * 1e-6) / tick)) & DW_TIME_MASK;
    return t;
}

static void ds_twr_distance_with_drift_and_wrap(void **state)
{
    const double distances[] = {0.5, 3.0, 12.345, 60.0, 99.0};
    for (size_t i = 0; i < sizeof distances / sizeof distances[0]; i++) {
        twr_ds_times_t t = exchange(distances[i], 20.0, -15.0, DW_TIME_MASK - 1000, 0x0123456789ull);
        int32_t mm = 0;
        assert_int_equal(twr_ds_distance(&t, &mm), TWR_OK);
        assert_true(fabs(mm - distances[i] * 1000.0) <= 10.0); /* one tick is 4.7 mm */
    }
    /* SS-TWR with the same clocks carries the drift error: ppm * reply time */
    twr_ds_times_t t = exchange(10.0, 20.0, -15.0, 100, 5000);
    int32_t mm = 0;
    assert_int_equal(twr_ss_distance(t.poll_tx, t.resp_rx, t.poll_rx, t.resp_tx, &mm), TWR_OK);
    double expected_error_mm = 0.5 * 35e-6 * 1500e-6 * SPEED_OF_LIGHT_AIR * 1000.0; /* ~7.9 m */
    assert_true(fabs(fabs(mm - 10000.0) - expected_error_mm) < 200.0);
    t = exchange(10.0, 0.0, 0.0, 100, 5000);
    assert_int_equal(twr_ss_distance(t.poll_tx, t.resp_rx, t.poll_rx, t.resp_tx, &mm), TWR_OK);
    assert_true(fabs(mm - 10000.0) <= 10.0);
}

static void impossible_and_out_of_range_results_are_rejected(void **state)
{
    int32_t mm;
    twr_ds_times_t t = exchange(150.0, 0, 0, 0, 0);
    assert_int_equal(twr_ds_distance(&t, &mm), TWR_ERR_RANGE);
    t = exchange(5.0, 0, 0, 0, 0);
    t.resp_tx = dw_add(t.resp_tx, (uint64_t)(DW_TICKS_PER_US * 100)); /* reply longer than round trip */
    assert_int_equal(twr_ds_distance(&t, &mm), TWR_ERR_IMPOSSIBLE);
    t = exchange(5.0, 0, 0, 0, 0);
    t.final_rx = dw_add(t.final_rx, (uint64_t)(DW_TICKS_PER_US * 60000)); /* 60 ms: beyond any real exchange */
    assert_int_equal(twr_ds_distance(&t, &mm), TWR_ERR_INTERVAL);
    /* over-compensated antenna delay at short range: slightly negative, kept */
    t = exchange(0.0, 0, 0, 0, 0);
    uint64_t over = (uint64_t)(1.0 / SPEED_OF_LIGHT_AIR / DW_TIME_UNIT_S); /* 1 m worth */
    t.resp_rx = dw_sub(t.resp_rx, over);
    t.final_rx = dw_sub(t.final_rx, over);
    t.poll_rx = dw_sub(t.poll_rx, over);
    assert_int_equal(twr_ds_distance(&t, &mm), TWR_OK);
    assert_true(mm < 0 && mm > -5000);
    t = exchange(0.0, 0, 0, 0, 0);
    over *= 8;
    t.resp_rx = dw_sub(t.resp_rx, over);
    t.final_rx = dw_sub(t.final_rx, over);
    t.poll_rx = dw_sub(t.poll_rx, over);
    assert_int_not_equal(twr_ds_distance(&t, &mm), TWR_OK);
}

static void antenna_delay_compensation(void **state)
{
    /* raw timestamps as the radio reports them before compensation: TX early by d, RX late by d */
    const uint16_t d = 16436;
    twr_ds_times_t t = exchange(7.0, 3, -3, 10, 20);
    twr_ds_times_t raw = {dw_sub(t.poll_tx, d), dw_add(t.resp_rx, d), dw_sub(t.final_tx, d),
                          dw_add(t.poll_rx, d), dw_sub(t.resp_tx, d), dw_add(t.final_rx, d)};
    int32_t mm;
    twr_result_t r = twr_ds_distance(&raw, &mm);
    assert_true(r != TWR_OK || fabs(mm - 7000.0) > 1000.0); /* uncompensated: way off (~154 m) */
    twr_ds_times_t fixed = {dw_tx_compensate(raw.poll_tx, d), dw_rx_compensate(raw.resp_rx, d),
                            dw_tx_compensate(raw.final_tx, d), dw_rx_compensate(raw.poll_rx, d),
                            dw_tx_compensate(raw.resp_tx, d), dw_rx_compensate(raw.final_rx, d)};
    assert_int_equal(twr_ds_distance(&fixed, &mm), TWR_OK);
    assert_true(fabs(mm - 7000.0) <= 10.0);
    assert_int_equal(dw_sub(5, DW_TIME_MASK), 6);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(frames_round_trip),
        cmocka_unit_test(ds_twr_distance_with_drift_and_wrap),
        cmocka_unit_test(impossible_and_out_of_range_results_are_rejected),
        cmocka_unit_test(antenna_delay_compensation),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
