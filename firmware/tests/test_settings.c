#include <string.h>

#include "harness.h"
#include "locar/settings.h"

typedef struct {
    uint8_t mem[2 * SETTINGS_SLOT_SIZE];
    int writes;
    bool fail_writes;
} fake_flash_t;

static bool rd(void *ctx, uint32_t off, void *buf, size_t len)
{
    fake_flash_t *f = ctx;
    memcpy(buf, f->mem + off, len);
    return true;
}

static bool wr(void *ctx, uint32_t off, const void *buf, size_t len)
{
    fake_flash_t *f = ctx;
    if (f->fail_writes) return false;
    memset(f->mem + off, 0xFF, SETTINGS_SLOT_SIZE);
    memcpy(f->mem + off, buf, len);
    f->writes++;
    return true;
}

static void erased_flash_gives_defaults(void **state)
{
    static fake_flash_t f;
    memset(f.mem, 0xFF, sizeof f.mem);
    settings_flash_t fl = {&f, rd, wr};
    settings_store_t st;
    assert_int_equal(settings_load(&st, &fl, 42), SETTINGS_DEFAULT_EMPTY);
    assert_int_equal(st.values.id, 42);
    assert_int_equal(st.values.rate_ms, 100);
    assert_int_equal(st.values.panid, 0xDECA);
    assert_null(settings_validate(&st.values));
}

static void save_and_reload_alternates_slots(void **state)
{
    static fake_flash_t f;
    memset(f.mem, 0xFF, sizeof f.mem);
    settings_flash_t fl = {&f, rd, wr};
    settings_store_t st;
    settings_load(&st, &fl, 7);
    st.values.rate_ms = 250;
    assert_true(settings_save(&st, &fl));
    assert_int_equal(st.slot, 0);
    st.values.channel = 2;
    assert_true(settings_save(&st, &fl));
    assert_int_equal(st.slot, 1);
    settings_store_t again;
    assert_int_equal(settings_load(&again, &fl, 7), SETTINGS_LOADED);
    assert_int_equal(again.values.rate_ms, 250);
    assert_int_equal(again.values.channel, 2);
    assert_int_equal(again.sequence, 2);
    /* a torn write of the newest slot falls back to the previous record */
    f.mem[SETTINGS_SLOT_SIZE + 14] ^= 0x55;
    assert_int_equal(settings_load(&again, &fl, 7), SETTINGS_LOADED);
    assert_int_equal(again.values.rate_ms, 250);
    assert_int_equal(again.values.channel, 5);
}

static void corruption_and_versions_are_reported(void **state)
{
    static fake_flash_t f;
    memset(f.mem, 0xFF, sizeof f.mem);
    settings_flash_t fl = {&f, rd, wr};
    settings_store_t st;
    settings_load(&st, &fl, 7);
    assert_true(settings_save(&st, &fl));
    f.mem[20] ^= 1; /* payload bit flip: CRC fails */
    assert_int_equal(settings_load(&st, &fl, 7), SETTINGS_DEFAULT_CORRUPT);
    assert_int_equal(st.values.id, 7);

    uint8_t rec[SETTINGS_RECORD_SIZE];
    settings_t s, out;
    uint32_t seq;
    settings_defaults(&s, 9);
    settings_encode(&s, 1, rec);
    assert_int_equal(settings_decode(rec, &out, &seq), SETTINGS_LOADED);
    assert_memory_equal(&s, &out, sizeof s);
    rec[4] = 2; /* a future version (CRC recomputed below) */
    extern uint32_t crc32_ieee(const void *, size_t);
    uint32_t crc = crc32_ieee(rec, 12 + SETTINGS_PAYLOAD_SIZE);
    memcpy(rec + 12 + SETTINGS_PAYLOAD_SIZE, &crc, 4);
    assert_int_equal(settings_decode(rec, &out, &seq), SETTINGS_DEFAULT_VERSION);
    /* valid CRC, field out of range */
    s.channel = 6;
    settings_encode(&s, 1, rec);
    assert_int_equal(settings_decode(rec, &out, &seq), SETTINGS_DEFAULT_INVALID);
}

static void validation_names_the_field(void **state)
{
    settings_t s;
    settings_defaults(&s, 3);
    s.rate_ms = 5;
    assert_string_equal(settings_validate(&s), "RATE");
    s.rate_ms = RATE_AUTO;
    assert_null(settings_validate(&s));
    s.timeout_ms = 100;
    assert_string_equal(settings_validate(&s), "TIMEOUT");
}

static void failed_write_keeps_the_store_consistent(void **state)
{
    static fake_flash_t f;
    memset(f.mem, 0xFF, sizeof f.mem);
    settings_flash_t fl = {&f, rd, wr};
    settings_store_t st;
    settings_load(&st, &fl, 7);
    f.fail_writes = true;
    assert_false(settings_save(&st, &fl));
    assert_int_equal(st.sequence, 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(erased_flash_gives_defaults),
        cmocka_unit_test(save_and_reload_alternates_slots),
        cmocka_unit_test(corruption_and_versions_are_reported),
        cmocka_unit_test(validation_names_the_field),
        cmocka_unit_test(failed_write_keeps_the_store_consistent),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
