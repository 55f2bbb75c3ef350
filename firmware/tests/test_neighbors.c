#include "harness.h"
#include "locar/neighbors.h"

static void add_update_and_threshold(void **state)
{
    neighbor_table_t nt;
    nt_init(&nt);
    uint16_t ev = 0;
    assert_int_equal(nt_on_advert(&nt, 1, 2, -60, false, 0, -90, EVICT_WEAKEST, &ev), NT_ADDED);
    assert_int_equal(nt_on_advert(&nt, 1, 2, -40, true, 10, -90, EVICT_WEAKEST, &ev), NT_UPDATED);
    assert_int_equal(nt.count, 1);
    assert_int_equal(nt.entries[0].rssi, -55); /* (3*-60 + -40)/4 */
    assert_true(nt.entries[0].wants_ranging);
    assert_int_equal(nt_on_advert(&nt, 1, 3, -95, false, 0, -90, EVICT_WEAKEST, &ev), NT_REJECTED_RSSI);
    assert_int_equal(nt_on_advert(&nt, 1, 1, -30, false, 0, -90, EVICT_WEAKEST, &ev), NT_REJECTED_ID);
    assert_int_equal(nt_on_advert(&nt, 1, 0xFFFF, -30, false, 0, -90, EVICT_WEAKEST, &ev), NT_REJECTED_ID);
    assert_non_null(nt_find(&nt, 2));
    assert_true(nt_remove(&nt, 2));
    assert_null(nt_find(&nt, 2));
}

static void fill(neighbor_table_t *nt)
{
    nt_init(nt);
    for (int i = 0; i < NT_CAPACITY; i++)
        assert_int_equal(nt_on_advert(nt, 1, (uint16_t)(100 + i), (int8_t)(-50 - i), false, (uint32_t)i * 10, -90,
                                      EVICT_WEAKEST, NULL),
                         NT_ADDED);
    assert_int_equal(nt->count, NT_CAPACITY);
}

static void eviction_schemes(void **state)
{
    neighbor_table_t nt;
    uint16_t ev = 0;
    fill(&nt);
    /* weakest: replaces the weakest (-81 dBm, id 131) only with a stronger newcomer */
    assert_int_equal(nt_on_advert(&nt, 1, 500, -85, false, 1000, -90, EVICT_WEAKEST, &ev), NT_REJECTED_FULL);
    assert_int_equal(nt_on_advert(&nt, 1, 500, -70, false, 1000, -90, EVICT_WEAKEST, &ev), NT_ADDED_EVICTED);
    assert_int_equal(ev, 131);
    assert_non_null(nt_find(&nt, 500));
    /* oldest: replaces the least recently heard (id 100, seen at t=0) */
    fill(&nt);
    assert_int_equal(nt_on_advert(&nt, 1, 501, -89, false, 1000, -90, EVICT_OLDEST, &ev), NT_ADDED_EVICTED);
    assert_int_equal(ev, 100);
    /* none: keeps everyone */
    fill(&nt);
    assert_int_equal(nt_on_advert(&nt, 1, 502, -20, false, 1000, -90, EVICT_NONE, &ev), NT_REJECTED_FULL);
    assert_null(nt_find(&nt, 502));
}

static int evicted_count;
static void count_evict(void *ctx, const neighbor_t *n) { evicted_count++; }

static void timeout_eviction_and_sorting(void **state)
{
    neighbor_table_t nt;
    nt_init(&nt);
    nt_on_advert(&nt, 1, 2, -80, false, 0, -90, EVICT_WEAKEST, NULL);
    nt_on_advert(&nt, 1, 3, -40, false, 5000, -90, EVICT_WEAKEST, NULL);
    nt_on_advert(&nt, 1, 4, -60, false, 8000, -90, EVICT_WEAKEST, NULL);
    nt_sort(&nt);
    assert_int_equal(nt.entries[0].id, 3);
    assert_int_equal(nt.entries[1].id, 4);
    assert_int_equal(nt.entries[2].id, 2);
    evicted_count = 0;
    assert_int_equal(nt_expire(&nt, 9000, 9000, count_evict, NULL), 0);
    assert_int_equal(nt_expire(&nt, 9001, 9000, count_evict, NULL), 1);
    assert_int_equal(evicted_count, 1);
    assert_null(nt_find(&nt, 2));
    assert_int_equal(nt_expire(&nt, 20000, 9000, count_evict, NULL), 2);
    assert_int_equal(nt.count, 0);
    /* millisecond counter wrap-around */
    nt_on_advert(&nt, 1, 5, -40, false, 0xFFFFFF00u, -90, EVICT_WEAKEST, NULL);
    assert_int_equal(nt_expire(&nt, 0x100, 9000, NULL, NULL), 0);
    assert_false(nt_any_wants_ranging(&nt));
    nt_on_advert(&nt, 1, 5, -40, true, 0x200, -90, EVICT_WEAKEST, NULL);
    assert_true(nt_any_wants_ranging(&nt));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(add_update_and_threshold),
        cmocka_unit_test(eviction_schemes),
        cmocka_unit_test(timeout_eviction_and_sorting),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
