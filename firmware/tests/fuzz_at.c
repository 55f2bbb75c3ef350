/* Bounded fuzz test of everything that parses outside input: the AT line assembler and dispatcher (over
 * a node's UART, inside a running 3-node simulation), UWB frames, BLE adverts and host frames.
 * Built with AddressSanitizer and UndefinedBehaviorSanitizer; any memory error aborts the test.
 * Fixed seed and iteration count (deterministic), with a wall-clock cap as a safety net. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "locar/advert.h"
#include "locar/crc.h"
#include "locar/report.h"
#include "simnet.h"

static uint64_t rng = 0xF022;
static uint32_t rnd(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (uint32_t)(rng >> 11);
}

static const char *const WORDS[] = {"AT", "AT+", "ID", "STARTBLE", "STOPBLE", "STARTUWB", "STOPUWB", "BOOTMODE",
                                    "RATE", "CHANNEL", "TXPOWER", "TIMEOUT", "STREAMMODE", "TWRMODE", "LEDMODE",
                                    "FORMAT", "STATUS", "COUNTERS", "VERSION", "NEIGHBORS", "CALIBRATE", "PANID",
                                    "EVICT", "RSSI", "TIME", "HELP", "AUTO", "0x", "-", "=", "?", ",", " ", "\r", "\n",
                                    "\r\n", "99999999999", "-2147483649", "0", "1", "7", "65535", "\b", "\x7f"};

static size_t random_chunk(uint8_t *buf, size_t cap)
{
    size_t n = 0;
    switch (rnd() % 3) {
    case 0: /* raw bytes */
        n = rnd() % cap;
        for (size_t i = 0; i < n; i++) buf[i] = (uint8_t)rnd();
        break;
    case 1: /* printable soup with line ends */
        n = rnd() % cap;
        for (size_t i = 0; i < n; i++) buf[i] = (rnd() % 16 == 0) ? '\n' : (uint8_t)(0x20 + rnd() % 95);
        break;
    default: /* command-shaped */
        while (n < cap - 16) {
            const char *w = WORDS[rnd() % (sizeof WORDS / sizeof WORDS[0])];
            size_t k = strlen(w);
            if (n + k >= cap) break;
            memcpy(buf + n, w, k);
            n += k;
            if (rnd() % 6 == 0) break;
        }
        break;
    }
    return n;
}

static int reply_ok(const char *r)
{
    size_t len = strlen(r);
    if (len && (uint8_t)r[0] == FRAME_MAGIC) { /* binary format: decode the reply frame */
        frame_decoder_t d;
        frame_decoder_init(&d);
        frame_t f;
        for (size_t i = 0; i < len; i++)
            if (frame_decoder_feed(&d, (uint8_t)r[i], &f) && f.type == FRAME_REPLY)
                return f.len == 4 && memcmp(f.payload, "OK\r\n", 4) == 0;
        return 0;
    }
    /* text/JSON: the reply to a bare AT is exactly OK (possibly after a boot banner from a RESET) */
    return len >= 4 && strcmp(r + len - 4, "OK\r\n") == 0;
}

int main(int argc, char **argv)
{
    const long iterations = argc > 1 ? atol(argv[1]) : 20000;
    const double cap_s = 20.0;
    clock_t start = clock();
    sim_node_cfg_t cfg[3] = {{.id = 1, .pos = {0, 0, 0}, .bootmode = 2, .rate_ms = 100},
                             {.id = 2, .pos = {3, 0, 0}, .bootmode = 2, .rate_ms = 100},
                             {.id = 3, .pos = {0, 0, 4}, .bootmode = 2, .rate_ms = 100}};
    air_params_t p = air_default_params();
    sim_t *s = sim_create(&p, cfg, 3, 77);
    uint64_t t = 100000000000ull; /* 100 ms: every node has booted */
    sim_run_until(s, t);
    long i;
    uint8_t buf[400];
    for (i = 0; i < iterations; i++) {
        if ((double)(clock() - start) / CLOCKS_PER_SEC > cap_s) break;
        size_t n = random_chunk(buf, sizeof buf);
        locar_node_t *node = sim_node(s, 0);
        locar_node_on_uart_rx(node, buf, n);
        /* radio input: random frames, half of them with a valid FCS so they reach the TWR logic */
        uint8_t fr[TWR_FRAME_MAX];
        size_t fl = 12 + rnd() % (TWR_FRAME_MAX - 11);
        for (size_t k = 0; k < fl; k++) fr[k] = (uint8_t)rnd();
        if (rnd() & 1) {
            fr[0] = 0x41, fr[1] = 0x88, fr[3] = 0xCA, fr[4] = 0xDE, fr[5] = 1, fr[6] = 0;
            fr[9] = (uint8_t)(0xA1 + rnd() % 4);
            uint16_t fcs = crc16_kermit(fr, fl - 2);
            fr[fl - 2] = (uint8_t)fcs, fr[fl - 1] = (uint8_t)(fcs >> 8);
        }
        locar_node_on_uwb_rx(node, fr, fl, ((uint64_t)rnd() << 8) & 0xFFFFFFFFFFull);
        locar_node_on_ble_advert(node, buf, n > 31 ? 31 : n, (int8_t)rnd());
        advert_t a;
        advert_parse(buf, n, &a);
        frame_decoder_t d;
        frame_decoder_init(&d);
        frame_t f;
        for (size_t k = 0; k < n; k++) frame_decoder_feed(&d, buf[k], &f);
        t += 2000000000ull; /* 2 ms of simulated time between chunks: timers keep firing */
        sim_run_until(s, t);
        if (i % 50 == 0) {
            const char *why = settings_validate(&sim_node(s, 0)->store.values);
            if (why) {
                fprintf(stderr, "iteration %ld: setting %s out of range\n", i, why);
                return 1;
            }
            locar_node_on_uart_rx(sim_node(s, 0), (const uint8_t *)"\r\n", 2);
            const char *r = sim_command(s, 0, "AT");
            if (!reply_ok(r)) {
                fprintf(stderr, "iteration %ld: node stopped answering AT: [%s]\n", i, r);
                return 1;
            }
        }
    }
    /* the other nodes kept working throughout */
    sim_command(s, 0, "AT+FORMAT 0");
    int rc = sim_pair(s, 1, 2)->count > 0 ? 0 : 1;
    printf("fuzz: %ld iterations in %.2f s CPU, node 1-2 ranges %u, node 0 bad lines %u\n", i,
           (double)(clock() - start) / CLOCKS_PER_SEC, sim_pair(s, 1, 2)->count, sim_node(s, 0)->stats.uart_bad_lines);
    sim_destroy(s);
    return rc;
}
