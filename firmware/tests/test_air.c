/* The simulated air (ports/host/air.c): clocks, time of flight, delayed TX, collisions, BLE. */
#include <math.h>
#include <stdlib.h>

#include "air.h"
#include "harness.h"
#include "locar/twr.h"

static air_t air;

static void two_nodes(double distance, int64_t drift_b)
{
    air_params_t p = air_default_params();
    air_init(&air, &p, 1);
    const double a[3] = {0, 0, 0}, b[3] = {distance, 0, 0};
    air_add_node(&air, 1, a, 0, 1000);
    air_add_node(&air, 2, b, drift_b, DW_TIME_MASK - 5000); /* wraps soon */
    for (int i = 0; i < 2; i++) air.nodes[i].uwb_on = air.nodes[i].rx_on = true;
}

static void clocks_tick_at_15_65_ps_and_wrap(void **state)
{
    two_nodes(10, 0);
    assert_int_equal(air_device_time(&air, 0, 0), 1000);
    /* 1 s = 63 897 600 000 ticks exactly */
    assert_int_equal(air_device_time(&air, 0, 1000000000000ull), (1000 + 63897600000ull) & DW_TIME_MASK);
    /* node 2 wraps through 2^40 */
    assert_true(air_device_time(&air, 1, 1000000ull) < 100000);
    two_nodes(10, 20000); /* +20 ppm */
    uint64_t ticks = dw_sub(air_device_time(&air, 1, 1000000000000ull), air_device_time(&air, 1, 0));
    assert_true(llabs((long long)ticks - (long long)(63897600000ull * 1.00002)) <= 1);
}

static void time_of_flight_and_delayed_tx(void **state)
{
    two_nodes(30.0, 0);
    air_delivery_t d[4];
    uint64_t raw_tx, done;
    int n = air_uwb_transmit(&air, 0, 20, AIR_NOW, 5000000000ull, &raw_tx, &done, d, 4);
    assert_int_equal(n, 1);
    assert_int_equal(d[0].node, 1);
    assert_true(air_delivery_ok(&air, &d[0]));
    /* rx - tx - both antenna delays = flight time, on clocks with offsets 1000 and 2^40-5000 */
    uint64_t t_rx0 = air_device_time(&air, 1, 0), t_tx0 = air_device_time(&air, 0, 0);
    double flight = (double)dw_sub(d[0].raw_rx, t_rx0) - (double)dw_sub(raw_tx, t_tx0) - 2 * 16436;
    assert_true(fabs(flight * DW_TIME_UNIT_S * 299702547.0 - 30.0) < 0.01);
    assert_int_equal(done - 5000000000ull, air_frame_duration_ps(20));
    /* delayed TX: the timestamp is the requested time with the low 9 bits cleared */
    uint64_t now = 6000000000ull, at = dw_add(air_device_time(&air, 0, now), 100000) | 0x1FF;
    n = air_uwb_transmit(&air, 0, 20, at, now, &raw_tx, &done, d, 4);
    assert_int_equal(n, 1);
    assert_int_equal(raw_tx, at & ~(uint64_t)0x1FF);
    /* a time already past is refused (no grace in the default parameters) */
    at = dw_sub(air_device_time(&air, 0, 7000000000ull), 1000);
    assert_int_equal(air_uwb_transmit(&air, 0, 20, at, 7000000000ull, &raw_tx, &done, d, 4), -1);
}

static void collisions_half_duplex_and_receiver_off(void **state)
{
    air_params_t p = air_default_params();
    air_init(&air, &p, 1);
    const double pos[3][3] = {{0, 0, 0}, {5, 0, 0}, {10, 0, 0}};
    for (int i = 0; i < 3; i++) {
        air_add_node(&air, (uint16_t)(i + 1), pos[i], 0, 0);
        air.nodes[i].uwb_on = air.nodes[i].rx_on = true;
    }
    air_delivery_t d1[4], d2[4];
    uint64_t raw, done;
    /* nodes 1 and 3 transmit 50 us apart: both frames overlap at node 2 */
    air_uwb_transmit(&air, 0, 20, AIR_NOW, 1000000000ull, &raw, &done, d1, 4);
    air_uwb_transmit(&air, 2, 20, AIR_NOW, 1050000000ull, &raw, &done, d2, 4);
    for (int k = 0; k < 2; k++) {
        if (d1[k].node == 1) assert_false(air_delivery_ok(&air, &d1[k]));
        if (d2[k].node == 1) assert_false(air_delivery_ok(&air, &d2[k]));
        /* node 1 and node 3 were each transmitting when the other's frame arrived: half duplex */
        if (d1[k].node == 2) assert_false(air_delivery_ok(&air, &d1[k]));
    }
    /* later, alone: received; with the receiver off: missed */
    int n = air_uwb_transmit(&air, 0, 20, AIR_NOW, 9000000000ull, &raw, &done, d1, 4);
    assert_int_equal(n, 2);
    assert_true(air_delivery_ok(&air, &d1[0]));
    air.nodes[d1[1].node].rx_on = false;
    assert_false(air_delivery_ok(&air, &d1[1]));
}

static void ble_reaches_scanners_in_range_with_rssi(void **state)
{
    air_params_t p = air_default_params();
    air_init(&air, &p, 1);
    const double pos[4][3] = {{0, 0, 0}, {1, 0, 0}, {10, 0, 0}, {150, 0, 0}};
    for (int i = 0; i < 4; i++) {
        air_add_node(&air, (uint16_t)(i + 1), pos[i], 0, 0);
        air.nodes[i].scanning = true;
    }
    air.nodes[2].scanning = false;
    int rx[4];
    int8_t rssi[4];
    int n = air_ble_receivers(&air, 0, rx, rssi, 4);
    assert_int_equal(n, 1); /* node 3 not scanning, node 4 beyond 100 m */
    assert_int_equal(rx[0], 1);
    assert_int_equal(rssi[0], -59);
    assert_int_equal(air_ble_rssi(10.0), -79);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(clocks_tick_at_15_65_ps_and_wrap),
        cmocka_unit_test(time_of_flight_and_delayed_tx),
        cmocka_unit_test(collisions_half_duplex_and_receiver_off),
        cmocka_unit_test(ble_reaches_scanners_in_range_with_rssi),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
