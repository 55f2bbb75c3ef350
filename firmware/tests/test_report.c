#include <string.h>

#include "harness.h"
#include "locar/bytes.h"
#include "locar/report.h"
#include "locar/settings.h"

static void binary_frames_round_trip_through_the_decoder(void **state)
{
    range_entry_t e[2] = {{.peer = 2, .range_mm = 1234, .rssi = -60, .flags = 3, .t_ms = 1000},
                          {.peer = 0xBEEF, .range_mm = -20, .rssi = -90, .flags = 2, .t_ms = 1001}};
    uint8_t payload[64], frame[96];
    size_t pl = payload_range(1, 1010, e, 2, payload, sizeof payload);
    assert_int_equal(pl, 7 + 24);
    size_t n = frame_encode(FRAME_RANGE, payload, pl, frame, sizeof frame);
    assert_int_equal(n, pl + FRAME_OVERHEAD);
    assert_int_equal(frame[0], '@');
    assert_int_equal(frame[1], REPORT_VERSION);
    assert_int_equal(frame[2], FRAME_RANGE);
    assert_int_equal(get_u16(frame + 3), pl);

    frame_decoder_t d;
    frame_decoder_init(&d);
    frame_t f;
    int got = 0;
    /* leading garbage, then the frame, a corrupted copy, then the frame again */
    const uint8_t junk[] = {0x00, 0x40, 0x07, 0x13};
    for (size_t i = 0; i < sizeof junk; i++) assert_false(frame_decoder_feed(&d, junk[i], &f));
    for (size_t i = 0; i < n; i++) got += frame_decoder_feed(&d, frame[i], &f);
    assert_int_equal(got, 1);
    assert_int_equal(f.type, FRAME_RANGE);
    assert_int_equal(f.len, pl);
    assert_memory_equal(f.payload, payload, pl);
    assert_int_equal(get_u16(f.payload + 7), 2);
    assert_int_equal((int32_t)get_u32(f.payload + 9), 1234);
    assert_int_equal((int32_t)get_u32(f.payload + 7 + 12 + 2), -20);
    frame[10] ^= 0xFF;
    got = 0;
    for (size_t i = 0; i < n; i++) got += frame_decoder_feed(&d, frame[i], &f);
    assert_int_equal(got, 0);
    assert_int_equal(d.crc_errors, 1);
    frame[10] ^= 0xFF;
    for (size_t i = 0; i < n; i++) got += frame_decoder_feed(&d, frame[i], &f);
    assert_int_equal(got, 1);
}

static void payload_layouts(void **state)
{
    uint8_t p[32];
    boot_info_t b = {.id = 0x1234, .fw_major = 0, .fw_minor = 1, .fw_patch = 0, .reset_reason = 2,
                     .settings_status = SETTINGS_DEFAULT_CORRUPT, .t_ms = 5};
    assert_int_equal(payload_boot(&b, p, sizeof p), 12);
    const uint8_t boot[] = {0x34, 0x12, 0, 1, 0, 2, 2, 1, 5, 0, 0, 0};
    assert_memory_equal(p, boot, sizeof boot);
    assert_int_equal(payload_drop(0x01020304, 7, DROP_EVICTED, p, sizeof p), 7);
    const uint8_t drop[] = {4, 3, 2, 1, 7, 0, 1};
    assert_memory_equal(p, drop, sizeof drop);
    assert_int_equal(payload_error(1, ERR_FLASH, "flash", p, sizeof p), 10);
    assert_memory_equal(p + 5, "flash", 5);
    assert_int_equal(payload_error(1, ERR_FLASH, "a very long message that will not fit in here", p, 12), 12);
    assert_int_equal(frame_encode(1, p, FRAME_MAX_PAYLOAD + 1, p, sizeof p), 0);
}

static void text_and_json_lines(void **state)
{
    char buf[256];
    textbuf_t tb;
    range_entry_t e = {.peer = 2, .range_mm = -45, .rssi = -61, .flags = RANGE_FLAG_INITIATOR, .t_ms = 1500};
    textbuf_init(&tb, buf, sizeof buf);
    text_range(&tb, false, 1, &e);
    assert_string_equal(buf, "+RANGE:1,1500,1,2,-0.045,-61,I\r\n");
    textbuf_init(&tb, buf, sizeof buf);
    e.range_mm = 12345;
    e.flags = 0;
    text_range(&tb, true, 1, &e);
    assert_string_equal(buf, "{\"v\":1,\"type\":\"range\",\"t_ms\":1500,\"self\":1,\"peer\":2,\"range_m\":12.345,"
                             "\"rssi\":-61,\"role\":\"R\"}\r\n");
    boot_info_t b = {.id = 9, .fw_minor = 1, .reset_reason = 1, .settings_status = SETTINGS_DEFAULT_CORRUPT};
    textbuf_init(&tb, buf, sizeof buf);
    text_boot(&tb, false, &b);
    assert_string_equal(buf, "+BOOT:1,0,9,0.1.0,software,defaults-corrupt\r\n");
    textbuf_init(&tb, buf, sizeof buf);
    text_drop(&tb, false, 10, 3, DROP_TIMEOUT);
    assert_string_equal(buf, "+DROP:1,10,3,timeout\r\n");
    textbuf_init(&tb, buf, sizeof buf);
    text_error(&tb, false, 10, 2, "flash");
    assert_string_equal(buf, "+ERROR:1,10,2,flash\r\n");
}

/* The byte-level examples printed in docs/firmware.md: the docs stay true while this passes. */
static void documented_examples(void **state)
{
    uint8_t p[128], f[160];
    range_entry_t e[2] = {{.peer = 2, .range_mm = 3012, .rssi = -69, .flags = 3, .t_ms = 1500},
                          {.peer = 3, .range_mm = 4007, .rssi = -71, .flags = 2, .t_ms = 1534}};
    size_t n = frame_encode(FRAME_RANGE, p, payload_range(1, 1600, e, 2, p, sizeof p), f, sizeof f);
    const uint8_t range[] = {0x40, 0x01, 0x02, 0x1F, 0x00, 0x01, 0x00, 0x40, 0x06, 0x00, 0x00, 0x02, 0x02,
                             0x00, 0xC4, 0x0B, 0x00, 0x00, 0xBB, 0x03, 0xDC, 0x05, 0x00, 0x00, 0x03, 0x00,
                             0xA7, 0x0F, 0x00, 0x00, 0xB9, 0x02, 0xFE, 0x05, 0x00, 0x00, 0x89, 0x79};
    assert_int_equal(n, sizeof range);
    assert_memory_equal(f, range, sizeof range);
    boot_info_t b = {.id = 1, .fw_minor = 1, .reset_reason = 1, .settings_status = SETTINGS_DEFAULT_CORRUPT};
    n = frame_encode(FRAME_BOOT, p, payload_boot(&b, p, sizeof p), f, sizeof f);
    const uint8_t boot[] = {0x40, 0x01, 0x04, 0x0C, 0x00, 0x01, 0x00, 0x00, 0x01, 0x00,
                            0x01, 0x02, 0x01, 0x00, 0x00, 0x00, 0x00, 0x74, 0x3E};
    assert_int_equal(n, sizeof boot);
    assert_memory_equal(f, boot, sizeof boot);
    n = frame_encode(FRAME_DROP, p, payload_drop(12000, 3, DROP_TIMEOUT, p, sizeof p), f, sizeof f);
    const uint8_t drop[] = {0x40, 0x01, 0x03, 0x07, 0x00, 0xE0, 0x2E, 0x00, 0x00, 0x03, 0x00, 0x00, 0x3A, 0xF8};
    assert_int_equal(n, sizeof drop);
    assert_memory_equal(f, drop, sizeof drop);
    n = frame_encode(FRAME_REPLY, (const uint8_t *)"+ID:1\r\nOK\r\n", 11, f, sizeof f);
    const uint8_t reply[] = {0x40, 0x01, 0x01, 0x0B, 0x00, 0x2B, 0x49, 0x44, 0x3A, 0x31,
                             0x0D, 0x0A, 0x4F, 0x4B, 0x0D, 0x0A, 0x14, 0x05};
    assert_int_equal(n, sizeof reply);
    assert_memory_equal(f, reply, sizeof reply);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(binary_frames_round_trip_through_the_decoder),
        cmocka_unit_test(payload_layouts),
        cmocka_unit_test(text_and_json_lines),
        cmocka_unit_test(documented_examples),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
