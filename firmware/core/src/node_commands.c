/* The AT command surface of a node: parsing a line, the handlers, the reply. */
#include <string.h>

#include "locar/node.h"
#include "node_internal.h"

#ifndef LOCAR_PLATFORM_NAME
#define LOCAR_PLATFORM_NAME "unknown"
#endif

/* ---------------------------------------------------------------- AT commands */

typedef struct {
    locar_node_t *n;
    const at_command_t *cmd;
    textbuf_t *tb;
} ctx_t;

typedef bool (*handler_t)(ctx_t *c);

static bool fail(ctx_t *c, const char *fmt, const char *detail)
{
    textbuf_printf(c->tb, "ERROR %s: ", c->cmd->name);
    textbuf_printf(c->tb, fmt, detail);
    textbuf_printf(c->tb, "\r\n");
    return false;
}

static bool save(ctx_t *c)
{
    if (!settings_save(&c->n->store, &c->n->flash)) {
        node_emit_error(c->n, ERR_FLASH, "settings flash write failed");
        textbuf_printf(c->tb, "ERROR %s: flash write failed, setting applied but not saved\r\n", c->cmd->name);
        return false;
    }
    return true;
}

#define NUMERIC_SETTING(fname, field, min, max, expect, after)                                  \
    static bool fname(ctx_t *c)                                                                 \
    {                                                                                           \
        long v;                                                                                 \
        if (c->cmd->argc == 0 || c->cmd->argc > 1 ||                                            \
            !at_parse_int(c->cmd->args[0], (min), (max), &v)) {                                 \
            if (c->cmd->argc == 0) {                                                            \
                textbuf_printf(c->tb, "+%s:%ld\r\n", c->cmd->name, (long)node_cfg(c->n)->field);     \
                return true;                                                                    \
            }                                                                                   \
            return fail(c, "expected %s", expect);                                              \
        }                                                                                       \
        node_cfg(c->n)->field = (__typeof__(node_cfg(c->n)->field))v;                                     \
        after;                                                                                  \
        return save(c);                                                                         \
    }

static void restart_uwb(locar_node_t *n)
{
    if (n->uwb_powered) {
        node_uwb_apply(n, false);
        node_apply_state(n);
    } else {
        node_update_advert(n);
    }
}

static bool valid_channel(long v) { return (v >= 1 && v <= 5) || v == 7; }

NUMERIC_SETTING(cmd_bootmode, bootmode, 0, 2, "0 (off), 1 (BLE) or 2 (BLE+UWB)", (void)0)
NUMERIC_SETTING(cmd_txpower, txpower, 0, 1, "0 (normal) or 1 (boosted)", restart_uwb(c->n))
NUMERIC_SETTING(cmd_timeout, timeout_ms, 1000, 60000, "1000..60000 ms", (void)0)
NUMERIC_SETTING(cmd_streammode, streammode, 0, 1, "0 (all neighbours) or 1 (updated only)", (void)0)
NUMERIC_SETTING(cmd_twrmode, twrmode, 0, 1, "0 (SS-TWR) or 1 (DS-TWR)", (void)0)
NUMERIC_SETTING(cmd_ledmode, ledmode, 0, 2, "0 (off), 1 (status) or 2 (ranging activity)", node_update_leds(c->n))
NUMERIC_SETTING(cmd_format, format, 0, 3, "0 (text), 1 (JSON), 2 (binary frames) or 3 (binary frames, protobuf ranges)", (void)0)
NUMERIC_SETTING(cmd_calibrate, antenna_delay, 0, 65535, "antenna delay 0..65535 DW1000 time units", (void)0)
NUMERIC_SETTING(cmd_evict, evict, 0, 2, "0 (weakest RSSI), 1 (oldest) or 2 (none: keep existing)", (void)0)
NUMERIC_SETTING(cmd_rssi, rssi_threshold, -120, 0, "RSSI threshold -120..0 dBm", (void)0)

static bool cmd_id(ctx_t *c)
{
    long v;
    if (c->cmd->argc == 0) {
        textbuf_printf(c->tb, "+ID:%u\r\n", node_cfg(c->n)->id);
        return true;
    }
    if (c->cmd->argc != 1 || !at_parse_int(c->cmd->args[0], 1, 0xFFFE, &v))
        return fail(c, "expected %s", "a node id 1..65534 (0 and 65535 are reserved)");
    node_cfg(c->n)->id = (uint16_t)v;
    nt_remove(&c->n->nt, (uint16_t)v);
    restart_uwb(c->n);
    return save(c);
}

static bool cmd_channel(ctx_t *c)
{
    long v;
    if (c->cmd->argc == 0) {
        textbuf_printf(c->tb, "+CHANNEL:%u\r\n", node_cfg(c->n)->channel);
        return true;
    }
    if (c->cmd->argc != 1 || !at_parse_int(c->cmd->args[0], 1, 7, &v) || !valid_channel(v))
        return fail(c, "expected %s", "a DW1000 channel: 1, 2, 3, 4, 5 or 7");
    node_cfg(c->n)->channel = (uint8_t)v;
    restart_uwb(c->n);
    return save(c);
}

static bool cmd_panid(ctx_t *c)
{
    long v;
    if (c->cmd->argc == 0) {
        textbuf_printf(c->tb, "+PANID:0x%04X\r\n", node_cfg(c->n)->panid);
        return true;
    }
    if (c->cmd->argc != 1 || !at_parse_int(c->cmd->args[0], 0, 0xFFFE, &v))
        return fail(c, "expected %s", "a PAN id 0..0xFFFE (decimal or 0x hex)");
    node_cfg(c->n)->panid = (uint16_t)v;
    restart_uwb(c->n);
    return save(c);
}

static bool cmd_rate(ctx_t *c)
{
    long v;
    if (c->cmd->argc == 0) {
        if (node_cfg(c->n)->rate_ms == RATE_AUTO) textbuf_printf(c->tb, "+RATE:AUTO,%lu\r\n", (unsigned long)locar_node_period_ms(c->n));
        else textbuf_printf(c->tb, "+RATE:%u\r\n", node_cfg(c->n)->rate_ms);
        return true;
    }
    const char *expect = "0 (listen only), 10..10000 ms, or AUTO (T_UWB from the density table)";
    if (c->cmd->argc != 1) return fail(c, "expected %s", expect);
    const char *a = c->cmd->args[0];
    if ((a[0] == 'A' || a[0] == 'a') && (a[1] == 'U' || a[1] == 'u') && (a[2] == 'T' || a[2] == 't') &&
        (a[3] == 'O' || a[3] == 'o') && a[4] == '\0')
        v = RATE_AUTO;
    else if (!at_parse_int(a, 0, 10000, &v) || (v > 0 && v < 10))
        return fail(c, "expected %s", expect);
    node_cfg(c->n)->rate_ms = (uint16_t)v;
    node_stop_polling(c->n);
    if (c->n->power.state == PWR_ACTIVE && c->n->uwb_wish && v != 0) node_arm_poll(c->n, 1000u);
    node_update_advert(c->n);
    return save(c);
}

static bool no_args(ctx_t *c)
{
    if (c->cmd->argc) {
        fail(c, "%s", "takes no argument");
        return false;
    }
    return true;
}

static bool cmd_startble(ctx_t *c)
{
    if (!no_args(c)) return false;
    c->n->ble_on = true;
    node_apply_state(c->n);
    return true;
}

static bool cmd_stopble(ctx_t *c)
{
    if (!no_args(c)) return false;
    c->n->ble_on = false;
    c->n->uwb_wish = false; /* ranging needs discovery */
    node_apply_state(c->n);
    return true;
}

static bool cmd_startuwb(ctx_t *c)
{
    if (!no_args(c)) return false;
    c->n->ble_on = true;
    c->n->uwb_wish = true;
    node_apply_state(c->n);
    return true;
}

static bool cmd_stopuwb(ctx_t *c)
{
    if (!no_args(c)) return false;
    c->n->uwb_wish = false;
    node_apply_state(c->n);
    return true;
}

static uint32_t hal_count(const locar_node_t *n, uint32_t (*hook)(void *ctx))
{
    return hook ? hook(n->hal->ctx) : 0u; /* a port without the hook never drops */
}

static bool cmd_status(ctx_t *c)
{
    if (!no_args(c)) return false;
    locar_node_t *n = c->n;
    uint64_t t = node_now_us(n);
    textbuf_printf(c->tb,
                   "+STATUS:state=%s,ble=%d,uwb=%d,wish=%d,neighbors=%u,period_ms=%lu,uptime_ms=%lu,"
                   "t_off_ms=%lu,t_idle_ms=%lu,t_active_ms=%lu,energy_mj=%lu,",
                   power_state_name(n->power.state), n->ble_on, n->uwb_powered, n->uwb_wish, n->nt.count,
                   (unsigned long)locar_node_period_ms(n), (unsigned long)(t / 1000u),
                   (unsigned long)(power_time_in_us(&n->power, PWR_OFF, t) / 1000u),
                   (unsigned long)(power_time_in_us(&n->power, PWR_IDLE, t) / 1000u),
                   (unsigned long)(power_time_in_us(&n->power, PWR_ACTIVE, t) / 1000u),
                   (unsigned long)power_energy_mj(&n->power, t));
    textbuf_printf(c->tb,
                   "polls=%lu,ranges_i=%lu,ranges_r=%lu,failures=%lu,timeouts=%lu,deferrals=%lu,rejected=%lu,"
                   "responded=%lu,busy=%lu,bad_frames=%lu,evictions=%lu,settings=%s,",
                   (unsigned long)n->stats.polls, (unsigned long)n->stats.ranges_initiator,
                   (unsigned long)n->stats.ranges_responder, (unsigned long)n->stats.failures,
                   (unsigned long)n->stats.timeouts, (unsigned long)n->stats.deferrals,
                   (unsigned long)n->stats.rejected, (unsigned long)n->stats.responded,
                   (unsigned long)n->stats.busy_ignored, (unsigned long)n->stats.rx_bad_frames,
                   (unsigned long)n->stats.evictions, settings_status_name(n->store.status));
    /* Keys are only ever added at the end: hosts that split on ',' and '=' read old and new firmware.
     * No more go here: at its widest the line is already 444 bytes on the board and up to 479 on a
     * 64-bit host (see reply_frame_len), so further counters go to AT+COUNTERS. */
    textbuf_printf(c->tb, "uart_dropped=%lu\r\n", (unsigned long)hal_count(n, n->hal->uart_dropped));
    return true;
}

/* AT+COUNTERS: error and diagnostic counters since boot, every key always sent. Each key is listed
 * once, here, so the reply and the bound on its length below cannot disagree; new keys go only at the
 * end. Every value is a uint32_t (checked in cmd_counters), so at most 10 digits on every platform.
 * uart_dropped and bad_frames are the same counters as in AT+STATUS: here the bytes and frames lost
 * on every link are in one line. */
#define LOCAR_COUNTERS(X)                                     \
    X(uart_dropped, hal_count(n, n->hal->uart_dropped))       \
    X(uart_rx_dropped, hal_count(n, n->hal->uart_rx_dropped)) \
    X(bad_lines, n->stats.uart_bad_lines)                     \
    X(bad_frames, n->stats.rx_bad_frames)                     \
    X(tx_errors, n->stats.tx_errors)                          \
    X(foreign_frames, n->stats.rx_foreign)                    \
    X(adverts_heard, n->stats.adverts)

/* The longest +COUNTERS line with its CRLF, every value at 4294967295: "+COUNTERS:" 10, then per key
 * ",key=" and 10 digits, less the first comma, then CRLF 2 (177 bytes today; see reply_frame_len). */
#define COUNTER_ITEM_MAX(key, value) +(sizeof("," #key "=4294967295") - 1u)
#define COUNTERS_LINE_MAX ((sizeof "+COUNTERS:" - 1u) - 1u LOCAR_COUNTERS(COUNTER_ITEM_MAX) + 2u)
_Static_assert(COUNTERS_LINE_MAX <= FRAME_MAX_PAYLOAD, "the +COUNTERS line must fit one REPLY frame");

static bool cmd_counters(ctx_t *c)
{
    if (!no_args(c)) return false;
    const locar_node_t *n = c->n;
    const char *sep = "";
    textbuf_printf(c->tb, "+COUNTERS:");
#define PRINT_COUNTER(key, value)                                                                     \
    _Static_assert(sizeof(value) == sizeof(uint32_t), #key ": COUNTERS_LINE_MAX assumes a uint32_t"); \
    textbuf_printf(c->tb, "%s" #key "=%lu", sep, (unsigned long)(value));                             \
    sep = ",";
    LOCAR_COUNTERS(PRINT_COUNTER)
#undef PRINT_COUNTER
    textbuf_printf(c->tb, "\r\n");
    return true;
}

static bool cmd_version(ctx_t *c)
{
    if (!no_args(c)) return false;
    textbuf_printf(c->tb, "+VERSION:%d.%d.%d,report=%d,settings=%d,platform=%s\r\n", FW_VERSION_MAJOR,
                   FW_VERSION_MINOR, FW_VERSION_PATCH, REPORT_VERSION, SETTINGS_VERSION,
                   LOCAR_PLATFORM_NAME);
    return true;
}

static bool cmd_neighbors(ctx_t *c)
{
    if (!no_args(c)) return false;
    locar_node_t *n = c->n;
    uint32_t t = node_now_ms(n);
    textbuf_printf(c->tb, "+NEIGHBORS:%u\r\n", n->nt.count);
    for (uint8_t i = 0; i < n->nt.count; i++) {
        const neighbor_t *nb = &n->nt.entries[i];
        textbuf_printf(c->tb, "+NEIGHBOR:%u,%d,", nb->id, nb->rssi);
        if (nb->range_mm == NT_NO_RANGE) textbuf_printf(c->tb, "-,");
        else {
            long v = nb->range_mm;
            textbuf_printf(c->tb, "%s%ld.%03ld,", v < 0 ? "-" : "", (v < 0 ? -v : v) / 1000, (v < 0 ? -v : v) % 1000);
        }
        textbuf_printf(c->tb, "%lu,%d,%lu,%lu\r\n", (unsigned long)(t - nb->last_seen_ms), nb->wants_ranging,
                       (unsigned long)nb->ranges_ok, (unsigned long)nb->ranges_failed);
    }
    return true;
}

static bool cmd_time(ctx_t *c)
{
    if (!no_args(c)) return false;
    textbuf_printf(c->tb, "+TIME:%lu\r\n", (unsigned long)node_now_ms(c->n));
    return true;
}

static bool cmd_reset(ctx_t *c)
{
    if (!no_args(c)) return false;
    settings_defaults(node_cfg(c->n), c->n->default_id);
    if (!save(c)) return false;
    c->n->reboot_requested = true;
    return true;
}

static bool cmd_reboot(ctx_t *c)
{
    if (!no_args(c)) return false;
    c->n->reboot_requested = true;
    return true;
}

static bool cmd_help(ctx_t *c);

static const struct {
    const char *name;
    handler_t handler;
} COMMANDS[] = {
    {"ID", cmd_id},           {"STARTBLE", cmd_startble},     {"STOPBLE", cmd_stopble},
    {"STARTUWB", cmd_startuwb}, {"STOPUWB", cmd_stopuwb},     {"BOOTMODE", cmd_bootmode},
    {"RATE", cmd_rate},       {"CHANNEL", cmd_channel},       {"TXPOWER", cmd_txpower},
    {"TIMEOUT", cmd_timeout}, {"STREAMMODE", cmd_streammode}, {"TWRMODE", cmd_twrmode},
    {"LEDMODE", cmd_ledmode}, {"FORMAT", cmd_format},         {"STATUS", cmd_status},
    {"COUNTERS", cmd_counters}, {"VERSION", cmd_version},     {"NEIGHBORS", cmd_neighbors},
    {"CALIBRATE", cmd_calibrate}, {"PANID", cmd_panid},       {"EVICT", cmd_evict},
    {"RSSI", cmd_rssi},       {"TIME", cmd_time},             {"RESET", cmd_reset},
    {"REBOOT", cmd_reboot},   {"HELP", cmd_help},
};

static bool cmd_help(ctx_t *c)
{
    if (!no_args(c)) return false;
    textbuf_printf(c->tb, "+HELP:");
    for (size_t i = 0; i < sizeof COMMANDS / sizeof COMMANDS[0]; i++)
        textbuf_printf(c->tb, "%sAT+%s", i ? "," : "", COMMANDS[i].name);
    textbuf_printf(c->tb, "\r\n");
    return true;
}

bool locar_node_execute(locar_node_t *n, const char *line)
{
    textbuf_t tb;
    textbuf_init(&tb, n->reply, sizeof n->reply);
    at_command_t cmd;
    bool ok = false;
    switch (at_parse(line, &cmd)) {
    case AT_PARSE_EMPTY: n->reply[0] = '\0'; return true;
    case AT_PARSE_NOT_AT: textbuf_printf(&tb, "ERROR expected a command starting with AT+ (try AT+HELP)\r\n"); break;
    case AT_PARSE_BAD_NAME: textbuf_printf(&tb, "ERROR malformed command name (try AT+HELP)\r\n"); break;
    case AT_PARSE_TOO_MANY_ARGS:
        textbuf_printf(&tb, "ERROR too many or too long arguments (at most %d)\r\n", AT_MAX_ARGS);
        break;
    case AT_PARSE_OK:
        if (cmd.name[0] == '\0') {
            ok = true;
            break;
        }
        for (size_t i = 0; i < sizeof COMMANDS / sizeof COMMANDS[0]; i++) {
            if (strcmp(cmd.name, COMMANDS[i].name) == 0) {
                ctx_t c = {.n = n, .cmd = &cmd, .tb = &tb};
                ok = COMMANDS[i].handler(&c);
                goto done;
            }
        }
        textbuf_printf(&tb, "ERROR unknown command AT+%s (try AT+HELP)\r\n", cmd.name);
        break;
    }
done:
    if (ok) textbuf_printf(&tb, "OK\r\n");
    if (tb.truncated) { /* never leave a reply without its final line */
        static const char tail[] = "\r\nERROR reply truncated\r\n";
        size_t at = sizeof n->reply - sizeof tail;
        memcpy(n->reply + at, tail, sizeof tail);
        ok = false;
    }
    return ok;
}

/* Length of the next REPLY frame's payload: as many whole lines of `text` as fit in one frame. A reply
 * may be up to REPLY_MAX bytes (AT+NEIGHBORS with a full table is about 1.3 KB) but a frame carries at
 * most FRAME_MAX_PAYLOAD, so a long reply goes out as several frames; cutting at line ends lets a host
 * parse every frame on its own and keeps the OK/ERROR line whole in the last frame. Only a single line
 * longer than a frame is cut, and no command writes one. The longest, +STATUS, is at most 444 bytes
 * with its CRLF on the board: "+STATUS:" 8, state=active 12, ble/uwb/wish 16, neighbors=32
 * (NT_CAPACITY) 12, period_ms=10000 15, the five time and energy fields at 10 digits (a 32-bit
 * unsigned long) 101, eleven counters at 4294967295 207, settings=defaults-corrupt 25,
 * uart_dropped=4294967295 23, 23 commas, CRLF 2. A 64-bit host prints up to 17 digits in each of the
 * five time and energy fields (2^64 us / 1000): 479. +COUNTERS is at most 177 on every platform (all
 * uint32_t): "+COUNTERS:" 10, uart_dropped= 13, uart_rx_dropped= 16, bad_lines= 10, bad_frames= 11,
 * tx_errors= 10, foreign_frames= 15, adverts_heard= 14, 7 x 10 digits, 6 commas, CRLF 2; a
 * _Static_assert (COUNTERS_LINE_MAX) keeps that within a frame as keys are added. */
static size_t reply_frame_len(const char *text, size_t len)
{
    if (len <= FRAME_MAX_PAYLOAD) return len;
    for (size_t end = FRAME_MAX_PAYLOAD; end > 0; end--)
        if (text[end - 1] == '\n') return end;
    return FRAME_MAX_PAYLOAD;
}

static void reply(locar_node_t *n)
{
    size_t len = strlen(n->reply);
    if (len == 0) return;
    if (!node_binary(n)) {
        node_emit_text(n, n->reply, len);
        return;
    }
    for (size_t at = 0; at < len;) {
        size_t chunk = reply_frame_len(n->reply + at, len - at);
        node_emit_frame(n, FRAME_REPLY, (const uint8_t *)n->reply + at, chunk);
        at += chunk;
    }
}

void locar_node_on_uart_rx(locar_node_t *n, const uint8_t *data, size_t len)
{
    for (size_t i = 0; i < len; i++) {
        at_line_status_t s = at_line_feed(&n->line, data[i]);
        if (s == AT_LINE_PENDING) continue;
        if (s == AT_LINE_READY) {
            locar_node_execute(n, n->line.buf);
        } else {
            n->stats.uart_bad_lines++;
            textbuf_t tb;
            textbuf_init(&tb, n->reply, sizeof n->reply);
            textbuf_printf(&tb, s == AT_LINE_TOO_LONG ? "ERROR line too long (max %d characters), discarded\r\n"
                                                      : "ERROR line held non-printable bytes, discarded\r\n",
                           AT_LINE_MAX - 1);
        }
        reply(n);
        if (n->reboot_requested) {
            n->reboot_requested = false;
            n->hal->reboot(n->hal->ctx);
            return; /* the port re-initialises; remaining bytes belong to the old life */
        }
    }
}

