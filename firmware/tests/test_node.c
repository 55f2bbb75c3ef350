/* The node's AT command surface and boot behaviour, with a fake HAL (no radio traffic: the multi-node
 * simulation test covers ranging). */
#include <stdio.h>
#include <string.h>

#include "harness.h"
#include "locar/advert.h"
#include "locar/node.h"

typedef struct {
    uint64_t now;
    char uart[8192];
    size_t uart_len;
    uint8_t flash[2 * SETTINGS_SLOT_SIZE];
    bool uwb_on;
    int reboots;
    uint32_t rng;
    bool timers[TIMER_COUNT];
    int adverts;
    uint32_t uart_dropped, uart_rx_dropped;
    bool uwb_tx_fails;
} fake_t;

static uint64_t f_now(void *c) { return ((fake_t *)c)->now; }
static void f_timer_start(void *c, locar_timer_t t, uint32_t d) { ((fake_t *)c)->timers[t] = true; }
static void f_timer_stop(void *c, locar_timer_t t) { ((fake_t *)c)->timers[t] = false; }
static void f_uart(void *c, const uint8_t *d, size_t n)
{
    fake_t *f = c;
    if (f->uart_len + n >= sizeof f->uart) n = sizeof f->uart - f->uart_len - 1;
    memcpy(f->uart + f->uart_len, d, n);
    f->uart_len += n;
    f->uart[f->uart_len] = '\0';
}
static uint32_t f_uart_dropped(void *c) { return ((fake_t *)c)->uart_dropped; }
static uint32_t f_uart_rx_dropped(void *c) { return ((fake_t *)c)->uart_rx_dropped; }
static bool f_read(void *c, uint32_t off, void *b, size_t n)
{
    memcpy(b, ((fake_t *)c)->flash + off, n);
    return true;
}
static bool f_write(void *c, uint32_t off, const void *b, size_t n)
{
    fake_t *f = c;
    memset(f->flash + off, 0xFF, SETTINGS_SLOT_SIZE);
    memcpy(f->flash + off, b, n);
    return true;
}
static void f_led(void *c, uint8_t l, bool on) {}
static uint32_t f_rng(void *c) { return ((fake_t *)c)->rng = ((fake_t *)c)->rng * 1103515245u + 12345u; }
static void f_reboot(void *c) { ((fake_t *)c)->reboots++; }
static bool f_uwb_power(void *c, bool on, const uwb_config_t *cfg)
{
    ((fake_t *)c)->uwb_on = on;
    return true;
}
static void f_uwb_rx(void *c, bool on) {}
static uint64_t f_uwb_time(void *c) { return (uint64_t)(((fake_t *)c)->now * DW_TICKS_PER_US) & DW_TIME_MASK; }
static bool f_uwb_tx(void *c, const uint8_t *fr, size_t n, uint64_t at) { return !((fake_t *)c)->uwb_tx_fails; }
static void f_adv(void *c, const uint8_t *p, size_t n, uint32_t i) { ((fake_t *)c)->adverts++; }
static void f_scan(void *c, bool on) {}

static fake_t fake;
static locar_hal_t hal = {.ctx = &fake,
                          .now_us = f_now,
                          .timer_start = f_timer_start,
                          .timer_stop = f_timer_stop,
                          .uart_write = f_uart,
                          .flash_read = f_read,
                          .flash_erase_write = f_write,
                          .led_set = f_led,
                          .rng = f_rng,
                          .reboot = f_reboot,
                          .uwb_power = f_uwb_power,
                          .uwb_rx_enable = f_uwb_rx,
                          .uwb_time = f_uwb_time,
                          .uwb_tx = f_uwb_tx,
                          .ble_advertise = f_adv,
                          .ble_scan = f_scan,
                          .twr_step_timeout_us = 3000};
static locar_node_t node;

static const char *cmd(const char *line)
{
    fake.uart_len = 0;
    fake.uart[0] = '\0';
    locar_node_on_uart_rx(&node, (const uint8_t *)line, strlen(line));
    locar_node_on_uart_rx(&node, (const uint8_t *)"\r\n", 2);
    return fake.uart;
}

static int setup(void **state)
{
    memset(&fake, 0, sizeof fake);
    memset(fake.flash, 0xFF, sizeof fake.flash);
    locar_node_init(&node, &hal, RESET_POWER_ON, 77);
    return 0;
}

static void boot_banner_and_defaults(void **state)
{
    assert_non_null(strstr(fake.uart, "+BOOT:1,0,77,0.1.0,power-on,defaults-empty\r\n"));
    assert_true(fake.uwb_on); /* default BOOTMODE 2 */
    assert_string_equal(cmd("AT"), "OK\r\n");
    assert_string_equal(cmd("AT+ID"), "+ID:77\r\nOK\r\n");
    assert_string_equal(cmd("AT+RATE"), "+RATE:100\r\nOK\r\n");
    assert_string_equal(cmd("AT+PANID"), "+PANID:0xDECA\r\nOK\r\n");
    assert_string_equal(cmd("AT+CALIBRATE"), "+CALIBRATE:16436\r\nOK\r\n");
}

static void every_setting_reads_back_and_validates(void **state)
{
    static const struct {
        const char *set, *get, *reply, *bad;
    } cases[] = {
        {"AT+ID 513", "AT+ID", "+ID:513", "AT+ID 0"},
        {"AT+BOOTMODE 1", "AT+BOOTMODE", "+BOOTMODE:1", "AT+BOOTMODE 3"},
        {"AT+RATE 250", "AT+RATE", "+RATE:250", "AT+RATE 5"},
        {"AT+RATE 0", "AT+RATE", "+RATE:0", "AT+RATE -1"},
        {"AT+CHANNEL 2", "AT+CHANNEL", "+CHANNEL:2", "AT+CHANNEL 6"},
        {"AT+TXPOWER 1", "AT+TXPOWER", "+TXPOWER:1", "AT+TXPOWER 2"},
        {"AT+TIMEOUT 15000", "AT+TIMEOUT", "+TIMEOUT:15000", "AT+TIMEOUT 999"},
        {"AT+STREAMMODE 0", "AT+STREAMMODE", "+STREAMMODE:0", "AT+STREAMMODE x"},
        {"AT+TWRMODE 0", "AT+TWRMODE", "+TWRMODE:0", "AT+TWRMODE 1 2"},
        {"AT+LEDMODE 2", "AT+LEDMODE", "+LEDMODE:2", "AT+LEDMODE 9"},
        {"AT+FORMAT 1", "AT+FORMAT", "+FORMAT:1", "AT+FORMAT 4"},
        {"AT+CALIBRATE 16400", "AT+CALIBRATE", "+CALIBRATE:16400", "AT+CALIBRATE 70000"},
        {"AT+PANID 0x1234", "AT+PANID", "+PANID:0x1234", "AT+PANID 0xFFFF"},
        {"AT+EVICT 1", "AT+EVICT", "+EVICT:1", "AT+EVICT 3"},
        {"AT+RSSI -80", "AT+RSSI", "+RSSI:-80", "AT+RSSI 5"},
    };
    char expect[64];
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        assert_string_equal(cmd(cases[i].set), "OK\r\n");
        snprintf(expect, sizeof expect, "%s\r\nOK\r\n", cases[i].reply);
        assert_string_equal(cmd(cases[i].get), expect);
        const char *r = cmd(cases[i].bad);
        assert_true(strncmp(r, "ERROR ", 6) == 0);
        assert_non_null(strstr(r, "expected"));
        assert_string_equal(cmd(cases[i].get), expect); /* a rejected value changes nothing */
    }
    assert_string_equal(cmd("AT+FORMAT 0"), "OK\r\n");
    assert_string_equal(cmd("AT+RATE AUTO"), "OK\r\n");
    assert_non_null(strstr(cmd("AT+RATE"), "+RATE:AUTO,"));
    /* settings survive a reboot */
    fake.uwb_on = false; /* a reboot resets the radio */
    locar_node_init(&node, &hal, RESET_SOFTWARE, 77);
    assert_non_null(strstr(fake.uart, "+BOOT:1,0,513,0.1.0,software,loaded"));
    assert_string_equal(cmd("AT+CHANNEL"), "+CHANNEL:2\r\nOK\r\n");
    assert_string_equal(cmd("AT+EVICT"), "+EVICT:1\r\nOK\r\n");
    assert_false(fake.uwb_on); /* BOOTMODE 1: BLE only, idle */
    assert_non_null(strstr(cmd("AT+STATUS"), "state=idle"));
}

static void errors_say_what_was_wrong(void **state)
{
    assert_string_equal(cmd("AT+FOO"), "ERROR unknown command AT+FOO (try AT+HELP)\r\n");
    assert_string_equal(cmd("hello"), "ERROR expected a command starting with AT+ (try AT+HELP)\r\n");
    assert_string_equal(cmd("AT+STATUS 1"), "ERROR STATUS: takes no argument\r\n");
    char big[400];
    memset(big, 'X', sizeof big - 1);
    big[sizeof big - 1] = '\0';
    assert_string_equal(cmd(big), "ERROR line too long (max 127 characters), discarded\r\n");
    assert_string_equal(cmd("AT+ID\x01"), "ERROR line held non-printable bytes, discarded\r\n");
    assert_string_equal(cmd("AT+ID"), "+ID:77\r\nOK\r\n");
    assert_non_null(strstr(cmd("AT+HELP"), "AT+NEIGHBORS"));
    assert_string_equal(cmd("AT+HELP junk"), "ERROR HELP: takes no argument\r\n"); /* as every other */
}

static void actions_and_power_states(void **state)
{
    assert_string_equal(cmd("AT+STOPUWB"), "OK\r\n");
    assert_false(fake.uwb_on);
    assert_non_null(strstr(cmd("AT+STATUS"), "state=idle,ble=1,uwb=0,wish=0"));
    assert_string_equal(cmd("AT+STOPBLE"), "OK\r\n");
    assert_non_null(strstr(cmd("AT+STATUS"), "state=off"));
    assert_string_equal(cmd("AT+STARTBLE"), "OK\r\n");
    assert_string_equal(cmd("AT+STARTUWB"), "OK\r\n");
    assert_true(fake.uwb_on);
    fake.now += 2000000;
    const char *s = cmd("AT+STATUS");
    assert_non_null(strstr(s, "state=active"));
    assert_non_null(strstr(s, "t_active_ms=2000"));
    assert_non_null(strstr(s, "energy_mj=1600")); /* 2 s x 800 mW */
    assert_string_equal(cmd("AT+TIME"), "+TIME:2000\r\nOK\r\n");
    assert_string_equal(cmd("AT+NEIGHBORS"), "+NEIGHBORS:0\r\nOK\r\n");
    assert_non_null(strstr(cmd("AT+VERSION"), "+VERSION:0.1.0,report=1,settings=1,platform=host"));
    assert_string_equal(cmd("AT+REBOOT"), "OK\r\n");
    assert_int_equal(fake.reboots, 1);
    assert_string_equal(cmd("AT+RATE 500"), "OK\r\n");
    assert_string_equal(cmd("AT+RESET"), "OK\r\n");
    assert_int_equal(fake.reboots, 2);
    locar_node_init(&node, &hal, RESET_SOFTWARE, 77);
    assert_string_equal(cmd("AT+RATE"), "+RATE:100\r\nOK\r\n");
}

static void numeric_arguments_reject_signs_empty_overflow_and_garbage(void **state)
{
    static const struct {
        const char *name, *valid;
    } commands[] = {{"ID", "513"},         {"BOOTMODE", "1"}, {"RATE", "250"},        {"CHANNEL", "2"},
                    {"TXPOWER", "1"},      {"TIMEOUT", "15000"}, {"STREAMMODE", "0"}, {"TWRMODE", "0"},
                    {"LEDMODE", "2"},      {"FORMAT", "1"},   {"CALIBRATE", "16400"}, {"PANID", "0x1234"},
                    {"EVICT", "1"},        {"RSSI", "-80"}};
    /* "%s" is the command's valid value: these break it with a sign, a suffix or a prefix */
    static const char *bad[] = {"%s -0", "%s -00", "%s -0x0", "%s=-0", "%s +%s", "%s=+%s", "%s --%s", "%s -+%s",
                                "%s %sx", "%s %s.0", "%s %s-", "%s x%s", "%s=", "%s= ", "%s=,",
                                "%s 99999999999999999999", "%s -99999999999999999999", "%s 0x", "%s -", "%s +"};
    char line[96], before[96], expect[48];
    for (size_t i = 0; i < sizeof commands / sizeof commands[0]; i++) {
        snprintf(line, sizeof line, "AT+%s", commands[i].name);
        snprintf(before, sizeof before, "%s", cmd(line));
        for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
            char name[24], form[48];
            snprintf(name, sizeof name, "AT+%s", commands[i].name);
            snprintf(form, sizeof form, "%s", bad[k]);
            /* the first %s is the command, a second one (if any) its valid value */
            if (strstr(strstr(form, "%s") + 2, "%s")) snprintf(line, sizeof line, form, name, commands[i].valid);
            else snprintf(line, sizeof line, form, name);
            const char *r = cmd(line);
            snprintf(expect, sizeof expect, "ERROR %s: expected ", commands[i].name);
            if (strncmp(r, expect, strlen(expect)) != 0 || strchr(r, '\n') != r + strlen(r) - 1)
                fail_msg("'%s' gave '%s'", line, r);
            snprintf(line, sizeof line, "AT+%s", commands[i].name);
            assert_string_equal(cmd(line), before); /* a rejected value changes nothing */
        }
    }
    assert_string_equal(cmd("AT+RATE -0"),
                        "ERROR RATE: expected 0 (listen only), 10..10000 ms, or AUTO (T_UWB from the density table)\r\n");
    /* the spellings accepted before still are */
    static const struct {
        const char *set, *get, *reply;
    } good[] = {{"AT+RATE 0", "AT+RATE", "+RATE:0\r\nOK\r\n"},       {"AT+RATE=10", "AT+RATE", "+RATE:10\r\nOK\r\n"},
                {"AT+RATE 0250", "AT+RATE", "+RATE:250\r\nOK\r\n"},  {"AT+RATE 0x64", "AT+RATE", "+RATE:100\r\nOK\r\n"},
                {"AT+CHANNEL 07", "AT+CHANNEL", "+CHANNEL:7\r\nOK\r\n"}, {"AT+PANID 0xdeca", "AT+PANID", "+PANID:0xDECA\r\nOK\r\n"},
                {"AT+PANID=0", "AT+PANID", "+PANID:0x0000\r\nOK\r\n"}, {"AT+RSSI 0", "AT+RSSI", "+RSSI:0\r\nOK\r\n"},
                {"AT+RSSI -120", "AT+RSSI", "+RSSI:-120\r\nOK\r\n"}, {"AT+RSSI=-0x5A", "AT+RSSI", "+RSSI:-90\r\nOK\r\n"},
                {"at+timeout 1000", "AT+TIMEOUT?", "+TIMEOUT:1000\r\nOK\r\n"}};
    for (size_t i = 0; i < sizeof good / sizeof good[0]; i++) {
        assert_string_equal(cmd(good[i].set), "OK\r\n");
        assert_string_equal(cmd(good[i].get), good[i].reply);
    }
}

static void status_reports_the_bytes_the_port_dropped(void **state)
{
    /* a port without the hook never drops: 0, so a host always finds the key */
    assert_non_null(strstr(cmd("AT+STATUS"), ",settings=defaults-empty,uart_dropped=0\r\nOK\r\n"));
    hal.uart_dropped = f_uart_dropped;
    fake.uart_dropped = 4294967295u;
    const char *s = cmd("AT+STATUS");
    hal.uart_dropped = NULL; /* before any assertion can fail: the other tests share the HAL */
    /* a new key goes last, so the keys before it keep their order and their values */
    assert_true(strncmp(s, "+STATUS:state=active,ble=1,uwb=1,wish=1,neighbors=0,", 52) == 0);
    assert_non_null(strstr(s, ",bad_frames=0,evictions=0,settings=defaults-empty,uart_dropped=4294967295\r\nOK\r\n"));
    assert_null(strstr(strstr(s, "\r\n") + 2, "+STATUS")); /* still one line */
    assert_true(strlen(s) < FRAME_MAX_PAYLOAD);
}

/* The value of `key` in the "+NAME:key=value,..." line of `s` as text ("" when the key is absent). */
static const char *reply_value(const char *s, const char *key)
{
    static char value[24];
    char needle[40];
    value[0] = '\0';
    const char *at = NULL;
    for (const char *lead = ":,"; *lead && !at; lead++) {
        snprintf(needle, sizeof needle, "%c%s=", *lead, key);
        at = strstr(s, needle);
    }
    if (!at) return value;
    at += strlen(needle);
    size_t len = strcspn(at, ",\r");
    if (len >= sizeof value) len = sizeof value - 1;
    memcpy(value, at, len);
    value[len] = '\0';
    return value;
}

static void uwb_frame_to_node(uint16_t panid, uint16_t dst, uint8_t function)
{
    twr_msg_t m = {.seq = 5, .panid = panid, .dst = dst, .src = 9, .function = function, .mode = 1};
    uint8_t frame[TWR_FRAME_MAX];
    size_t len = twr_encode(&m, frame, sizeof frame);
    assert_true(len > 0);
    locar_node_on_uwb_rx(&node, frame, len, 1000);
}

static void advert_to_node(uint16_t id, uint16_t panid)
{
    advert_t a = {.id = id, .flags = ADV_FLAG_UWB_ON, .panid = panid};
    uint8_t adv[32];
    size_t n = advert_build(&a, adv, sizeof adv);
    locar_node_on_ble_advert(&node, adv, n, -60);
}

#define ZERO_COUNTERS                                                                                    \
    "+COUNTERS:uart_dropped=0,uart_rx_dropped=0,bad_lines=0,bad_frames=0,tx_errors=0,foreign_frames=0," \
    "adverts_heard=0\r\nOK\r\n"

/* AT+COUNTERS reports every error and diagnostic counter, each key always, each provoked here the way
 * it happens on a board; AT+STATUS stays as it was. */
static void counters_report_every_error_the_node_counts(void **state)
{
    /* none happened yet; a port without the hooks never drops */
    assert_string_equal(cmd("AT+COUNTERS"), ZERO_COUNTERS);
    assert_string_equal(cmd("AT+COUNTERS 1"), "ERROR COUNTERS: takes no argument\r\n");
    assert_string_equal(cmd("at+counters?"), ZERO_COUNTERS); /* as any other query */
    assert_non_null(strstr(cmd("AT+HELP"), ",AT+STATUS,AT+COUNTERS,AT+VERSION,"));

    /* two discarded command lines: too long, and holding a control byte */
    char big[200];
    memset(big, 'X', sizeof big - 1);
    big[sizeof big - 1] = '\0';
    assert_non_null(strstr(cmd(big), "ERROR line too long"));
    assert_non_null(strstr(cmd("AT+ID\x01"), "ERROR line held non-printable"));
    assert_string_equal(cmd(""), ""); /* a blank line is not a bad one */
    /* UWB: a frame that does not decode is bad; one of our PAN for another node is foreign; one of
     * another PAN is not ours at all */
    static const uint8_t garbage[] = {0x41, 0x88, 0x05};
    locar_node_on_uwb_rx(&node, garbage, sizeof garbage, 1000);
    uwb_frame_to_node(0xDECA, 1234, TWR_FC_POLL);
    uwb_frame_to_node(0xDECA, 1234, TWR_FC_REPORT);
    uwb_frame_to_node(0x1111, 1234, TWR_FC_POLL);
    /* a poll for us whose response the radio refuses (delayed TX too late) is a TX error */
    fake.uwb_tx_fails = true;
    uwb_frame_to_node(0xDECA, 77, TWR_FC_POLL);
    fake.uwb_tx_fails = false;
    /* BLE: adverts of our PAN are heard (two from one neighbour count twice), another PAN's are not */
    advert_to_node(300, 0xDECA);
    advert_to_node(300, 0xDECA);
    advert_to_node(301, 0xDECA);
    advert_to_node(302, 0x1111);
    /* the port's own byte counts come through its hooks */
    hal.uart_dropped = f_uart_dropped;
    hal.uart_rx_dropped = f_uart_rx_dropped;
    fake.uart_dropped = 17;
    fake.uart_rx_dropped = 4294967295u;
    static char counters[REPLY_MAX], status[REPLY_MAX];
    snprintf(counters, sizeof counters, "%s", cmd("AT+COUNTERS"));
    snprintf(status, sizeof status, "%s", cmd("AT+STATUS"));
    hal.uart_dropped = NULL; /* before any assertion can fail: the other tests share the HAL */
    hal.uart_rx_dropped = NULL;
    assert_string_equal(counters, "+COUNTERS:uart_dropped=17,uart_rx_dropped=4294967295,bad_lines=2,bad_frames=1,"
                                  "tx_errors=1,foreign_frames=2,adverts_heard=3\r\nOK\r\n");
    /* AT+STATUS: the same uart_dropped and bad_frames, still last and unchanged, nothing added */
    assert_non_null(strstr(status, ",neighbors=2,"));
    assert_non_null(strstr(status, ",responded=0,busy=0,bad_frames=1,evictions=0,settings=defaults-empty,"
                                   "uart_dropped=17\r\nOK\r\n"));
    assert_null(strstr(status, "bad_lines"));

    /* the radio accepts the next response: responded, not a TX error */
    uwb_frame_to_node(0xDECA, 77, TWR_FC_POLL);
    assert_string_equal(reply_value(cmd("AT+STATUS"), "responded"), "1");
    assert_string_equal(reply_value(cmd("AT+COUNTERS"), "tx_errors"), "1");
    assert_string_equal(reply_value(cmd("AT+COUNTERS"), "uart_dropped"), "0"); /* the first key, hook gone */

    /* counters are since boot */
    locar_node_init(&node, &hal, RESET_SOFTWARE, 77);
    assert_string_equal(cmd("AT+COUNTERS"), ZERO_COUNTERS);
}

/* Every counter at 4294967295: the +COUNTERS line is 177 bytes with its CRLF (the computation above
 * reply_frame_len) and reaches the host whole in one REPLY frame, every key in its place. */
static void counters_line_fits_one_frame_with_every_counter_at_its_maximum(void **state)
{
    memset(&node.stats, 0xFF, sizeof node.stats);
    fake.uart_dropped = fake.uart_rx_dropped = 4294967295u;
    hal.uart_dropped = f_uart_dropped;
    hal.uart_rx_dropped = f_uart_rx_dropped;
    static char text[REPLY_MAX], framed[REPLY_MAX];
    snprintf(text, sizeof text, "%s", cmd("AT+COUNTERS"));
    cmd("AT+FORMAT 2");
    cmd("AT+COUNTERS");
    size_t framed_len = fake.uart_len;
    memcpy(framed, fake.uart, framed_len);
    cmd("AT+FORMAT 0");
    hal.uart_dropped = NULL; /* before any assertion can fail: the other tests share the HAL */
    hal.uart_rx_dropped = NULL;

    assert_string_equal(text, "+COUNTERS:uart_dropped=4294967295,uart_rx_dropped=4294967295,bad_lines=4294967295,"
                              "bad_frames=4294967295,tx_errors=4294967295,foreign_frames=4294967295,"
                              "adverts_heard=4294967295\r\nOK\r\n");
    size_t line = (size_t)(strstr(text, "\r\n") + 2 - text);
    assert_int_equal(line, 177);
    assert_true(line <= FRAME_MAX_PAYLOAD);

    /* FORMAT 2: the whole reply in one REPLY frame */
    frame_decoder_t d;
    frame_decoder_init(&d);
    frame_t f;
    int frames = 0;
    for (size_t i = 0; i < framed_len; i++) {
        if (!frame_decoder_feed(&d, (uint8_t)framed[i], &f)) continue;
        frames++;
        assert_int_equal(f.type, FRAME_REPLY);
        assert_int_equal(f.len, strlen(text));
        assert_memory_equal(f.payload, text, f.len);
    }
    assert_int_equal(d.crc_errors, 0);
    assert_int_equal(frames, 1);
}

/* Every AT+STATUS value at its widest: 444 bytes with its CRLF on the board, at most a frame on a
 * 64-bit host (the computation above reply_frame_len), ending in uart_dropped as always. */
static void status_line_fits_one_frame_with_every_value_at_its_widest(void **state)
{
    memset(&node.stats, 0xFF, sizeof node.stats); /* every counter at 4294967295 */
    node.nt.count = NT_CAPACITY;
    node.store.status = SETTINGS_DEFAULT_CORRUPT;
    node.store.values.rate_ms = 10000; /* period_ms: 5 digits, as wide as any */
    /* the board's widest: a 32-bit unsigned long, so 10 digits in each time and energy field */
    fake.now = 9999999999999ull;
    node.power.state = PWR_ACTIVE;
    node.power.since_us = fake.now;
    node.power.time_us[PWR_OFF] = node.power.time_us[PWR_IDLE] = node.power.time_us[PWR_ACTIVE] = 9999999999999ull;
    fake.uart_dropped = 4294967295u;
    hal.uart_dropped = f_uart_dropped;
    static char text[REPLY_MAX], widest[REPLY_MAX];
    snprintf(text, sizeof text, "%s", cmd("AT+STATUS"));
    /* a 64-bit host's unsigned long prints up to 17 digits there (2^64 us / 1000) */
    fake.now = UINT64_MAX;
    node.power.since_us = fake.now;
    node.power.time_us[PWR_OFF] = node.power.time_us[PWR_IDLE] = node.power.time_us[PWR_ACTIVE] = UINT64_MAX;
    snprintf(widest, sizeof widest, "%s", cmd("AT+STATUS"));
    hal.uart_dropped = NULL; /* before any assertion can fail: the other tests share the HAL */

    assert_int_equal(strstr(text, "\r\n") + 2 - text, 444);
    assert_non_null(strstr(text, ",uptime_ms=9999999999,t_off_ms=9999999999,t_idle_ms=9999999999,"
                                 "t_active_ms=9999999999,energy_mj=8199999999,polls=4294967295,"));
    assert_non_null(strstr(text, ",settings=defaults-corrupt,uart_dropped=4294967295\r\nOK\r\n"));
    assert_true((size_t)(strstr(widest, "\r\n") + 2 - widest) <= FRAME_MAX_PAYLOAD);
    assert_non_null(strstr(widest, ",settings=defaults-corrupt,uart_dropped=4294967295\r\nOK\r\n"));
    if (sizeof(unsigned long) == 8) assert_non_null(strstr(widest, ",uptime_ms=18446744073709551,"));
}

static void corrupt_settings_are_announced_at_boot(void **state)
{
    cmd("AT+RATE 300");
    fake.flash[20] ^= 0x10;
    fake.uart_len = 0;
    locar_node_init(&node, &hal, RESET_WATCHDOG, 77);
    assert_non_null(strstr(fake.uart, "+BOOT:1,0,77,0.1.0,watchdog,defaults-corrupt\r\n"));
    assert_string_equal(cmd("AT+RATE"), "+RATE:100\r\nOK\r\n");
}

static void binary_format_wraps_replies_in_frames(void **state)
{
    /* the reply to the switch already comes in the new format */
    const char *r = cmd("AT+FORMAT 2");
    assert_int_equal(r[0], FRAME_MAGIC);
    r = cmd("AT+ID");
    frame_decoder_t d;
    frame_decoder_init(&d);
    frame_t f;
    int frames = 0;
    for (size_t i = 0; i < fake.uart_len; i++) frames += frame_decoder_feed(&d, (uint8_t)r[i], &f);
    assert_int_equal(frames, 1);
    assert_int_equal(f.type, FRAME_REPLY);
    assert_int_equal(f.len, strlen("+ID:77\r\nOK\r\n"));
    assert_memory_equal(f.payload, "+ID:77\r\nOK\r\n", f.len);
    fake.uart_len = 0;
    locar_node_init(&node, &hal, RESET_PIN, 77);
    frames = 0;
    for (size_t i = 0; i < fake.uart_len; i++) frames += frame_decoder_feed(&d, (uint8_t)fake.uart[i], &f);
    assert_int_equal(frames, 1);
    assert_int_equal(f.type, FRAME_BOOT);
    assert_int_equal(f.payload[5], RESET_PIN);
}

/* A reply longer than one frame (AT+NEIGHBORS with a full table, about 1.3 KB) must reach the host
 * whole in the binary formats: several REPLY frames, each within FRAME_MAX_PAYLOAD and holding whole
 * lines, whose payloads together are the text reply and whose last one ends in OK. */
static void long_binary_replies_span_frames_of_whole_lines(void **state)
{
    fake.now = 1000000;
    for (int i = 0; i < NT_CAPACITY; i++) {
        advert_t a = {.id = (uint16_t)(60000 + i), .flags = ADV_FLAG_UWB_ON, .panid = 0xDECA};
        uint8_t adv[32];
        size_t n = advert_build(&a, adv, sizeof adv);
        locar_node_on_ble_advert(&node, adv, n, (int8_t)(-40 - i));
    }
    fake.now = 123456789012ull; /* up for ~34 h: long "ms since heard" fields */
    static char text[REPLY_MAX];
    snprintf(text, sizeof text, "%s", cmd("AT+NEIGHBORS"));
    size_t text_len = strlen(text);
    assert_true(text_len > 2 * FRAME_MAX_PAYLOAD); /* needs at least three frames */
    assert_string_equal(text + text_len - 6, "\r\nOK\r\n");

    static const char *const formats[] = {"AT+FORMAT 2", "AT+FORMAT 3"};
    for (size_t k = 0; k < sizeof formats / sizeof formats[0]; k++) {
        cmd(formats[k]);
        cmd("AT+NEIGHBORS");
        frame_decoder_t d;
        frame_decoder_init(&d);
        frame_t f;
        static char joined[REPLY_MAX];
        size_t joined_len = 0;
        int frames = 0;
        for (size_t i = 0; i < fake.uart_len; i++) {
            if (!frame_decoder_feed(&d, (uint8_t)fake.uart[i], &f)) continue;
            frames++;
            assert_int_equal(f.type, FRAME_REPLY);
            assert_true(f.len >= 2 && f.len <= FRAME_MAX_PAYLOAD);
            assert_memory_equal(f.payload + f.len - 2, "\r\n", 2); /* no line is split across frames */
            assert_true(joined_len + f.len <= sizeof joined);
            memcpy(joined + joined_len, f.payload, f.len);
            joined_len += f.len;
        }
        assert_int_equal(d.crc_errors, 0);
        assert_true(frames >= 3);
        assert_int_equal(joined_len, text_len);
        assert_memory_equal(joined, text, text_len); /* every line arrives, in order */
        assert_memory_equal(f.payload + f.len - 4, "OK\r\n", 4);
        assert_true(f.len == 4 || f.payload[f.len - 5] == '\n');
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup(boot_banner_and_defaults, setup),
        cmocka_unit_test_setup(every_setting_reads_back_and_validates, setup),
        cmocka_unit_test_setup(errors_say_what_was_wrong, setup),
        cmocka_unit_test_setup(numeric_arguments_reject_signs_empty_overflow_and_garbage, setup),
        cmocka_unit_test_setup(actions_and_power_states, setup),
        cmocka_unit_test_setup(status_reports_the_bytes_the_port_dropped, setup),
        cmocka_unit_test_setup(counters_report_every_error_the_node_counts, setup),
        cmocka_unit_test_setup(counters_line_fits_one_frame_with_every_counter_at_its_maximum, setup),
        cmocka_unit_test_setup(status_line_fits_one_frame_with_every_value_at_its_widest, setup),
        cmocka_unit_test_setup(corrupt_settings_are_announced_at_boot, setup),
        cmocka_unit_test_setup(binary_format_wraps_replies_in_frames, setup),
        cmocka_unit_test_setup(long_binary_replies_span_frames_of_whole_lines, setup),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
