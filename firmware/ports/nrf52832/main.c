/* nRF52832 (DWM1001) port: the HAL over the register-level drivers, and the main loop.
 * Everything is polled from one loop except UART reception and the RTC overflow (interrupts). */
#include <string.h>

#include "ble_radio.h"
#include "board.h"
#include "dw1000.h"
#include "locar/node.h"
#include "nrf52.h"

static locar_node_t node;
static uint64_t timer_deadline[TIMER_COUNT];
static bool reboot_requested;
static bool uwb_started;

static uint64_t h_now_us(void *ctx) { return board_now_us(); }
static void h_timer_start(void *ctx, locar_timer_t t, uint32_t d) { timer_deadline[t] = board_now_us() + d + 1; }
static void h_timer_stop(void *ctx, locar_timer_t t) { timer_deadline[t] = 0; }
/* Without flow control the UARTE sends at line rate whether or not the host reads, so a full TX ring
 * always drains unless the UARTE itself has stopped (no ENDTX). h_uart therefore waits for room only
 * as long as a working UART can need for the largest write, a whole text reply (under REPLY_MAX
 * bytes; binary replies go out in frames of at most 519): behind a full ring and the DMA chunk in
 * flight, room for m bytes opens within UART_TX_CHUNK x ceil(m / UART_TX_CHUNK) <= REPLY_MAX byte
 * times; two chunks more as margin (restarts between chunks, the 30 us clock). 8N1 is 10 bits a
 * byte: 86.9 us at the UARTE's 115200 setting (115108 baud), 87 here, so (2048 + 128) x 87 us =
 * 189 ms, well inside the 2 s watchdog. What is left after that is dropped and counted (AT+STATUS
 * uart_dropped), and until a byte fits again later writes do not wait at all: a stopped UARTE costs
 * one wait, not one per report. */
#define UART_BYTE_US ((10u * 1000000u + UART_BAUD - 1u) / UART_BAUD)
#define UART_TX_WAIT_US ((REPLY_MAX + 2u * UART_TX_CHUNK) * UART_BYTE_US)
static uint32_t uart_dropped;
static bool uart_stalled; /* the last wait ran out and no byte has fitted since */
static void h_uart(void *ctx, const uint8_t *d, size_t n)
{
    uint64_t deadline = board_now_us() + UART_TX_WAIT_US;
    for (;;) {
        size_t k = uart_write(d, n);
        d += k;
        n -= k;
        if (k) uart_stalled = false; /* the ring drained: the UARTE is sending */
        if (!n) return;
        if (uart_stalled || board_now_us() >= deadline) break;
        uart_poll();
    }
    uart_stalled = true;
    uart_dropped += (uint32_t)n;
}
static uint32_t h_uart_dropped(void *ctx) { return uart_dropped; }
static uint32_t h_uart_rx_dropped(void *ctx) { return uart_rx_dropped(); }
static bool h_flash_read(void *ctx, uint32_t off, void *buf, size_t len) { return flash_read(off, buf, len); }
static bool h_flash_write(void *ctx, uint32_t off, const void *buf, size_t len)
{
    return flash_erase_write(off, buf, len);
}
static void h_led(void *ctx, uint8_t led, bool on) { board_led(led, on); }
/* xorshift32 seeded once from the hardware RNG: the RNG peripheral needs ~0.5 ms per 32-bit value,
 * too slow for the main loop */
static uint32_t rng_state;
static uint32_t fast_random(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}
static uint32_t h_rng(void *ctx) { return fast_random(); }
static void h_reboot(void *ctx) { reboot_requested = true; }
static bool h_uwb_power(void *ctx, bool on, const uwb_config_t *c)
{
    if (on) {
        uwb_started = dw1000_start(c->channel, c->txpower != 0, c->panid, c->short_addr);
        return uwb_started;
    }
    if (uwb_started) dw1000_stop();
    uwb_started = false;
    return true;
}
static void h_uwb_rx(void *ctx, bool on)
{
    if (uwb_started) dw1000_rx_enable(on);
}
static uint64_t h_uwb_time(void *ctx) { return uwb_started ? dw1000_time() : 0; }
static bool h_uwb_tx(void *ctx, const uint8_t *frame, size_t len, uint64_t at)
{
    return uwb_started && dw1000_tx(frame, len, at == UWB_TX_NOW ? 0 : at);
}
static void h_ble_adv(void *ctx, const uint8_t *p, size_t n, uint32_t interval)
{
    ble_set_advert(p, n, interval, board_now_us());
}
static void h_ble_scan(void *ctx, bool on) { ble_set_scan(on); }

static const locar_hal_t hal = {.ctx = NULL,
                                .now_us = h_now_us,
                                .timer_start = h_timer_start,
                                .timer_stop = h_timer_stop,
                                .uart_write = h_uart,
                                .uart_dropped = h_uart_dropped,
                                .uart_rx_dropped = h_uart_rx_dropped,
                                .flash_read = h_flash_read,
                                .flash_erase_write = h_flash_write,
                                .led_set = h_led,
                                .rng = h_rng,
                                .reboot = h_reboot,
                                .uwb_power = h_uwb_power,
                                .uwb_rx_enable = h_uwb_rx,
                                .uwb_time = h_uwb_time,
                                .uwb_tx = h_uwb_tx,
                                .ble_advertise = h_ble_adv,
                                .ble_scan = h_ble_scan,
                                .twr_step_timeout_us = 3000};

static void on_advert(const uint8_t *ad, size_t len, int8_t rssi) { locar_node_on_ble_advert(&node, ad, len, rssi); }

int main(void)
{
    board_init();
    rng_state = board_random() | 1u;
    uart_init();
    spim_init(SPIM_FREQ_M2);
    uint8_t addr[6];
    board_device_address(addr);
    ble_init(addr);
    locar_node_init(&node, &hal, (reset_reason_t)board_reset_reason(), board_device_id16());
    watchdog_start(2000);
    for (;;) {
        watchdog_feed();
        uint8_t buf[64];
        size_t n = uart_read(buf, sizeof buf);
        if (n) locar_node_on_uart_rx(&node, buf, n);
        uart_poll();
        if (uwb_started) {
            dw1000_event_t ev;
            if (dw1000_poll(&ev)) {
                if (ev.tx_done) locar_node_on_uwb_tx_done(&node, ev.tx_time);
                if (ev.rx_ok) locar_node_on_uwb_rx(&node, ev.frame, ev.len, ev.rx_time);
            }
        }
        uint64_t now = board_now_us();
        ble_poll(now, fast_random, on_advert);
        for (int t = 0; t < TIMER_COUNT; t++) {
            if (timer_deadline[t] && timer_deadline[t] <= now) {
                timer_deadline[t] = 0;
                locar_node_on_timer(&node, (locar_timer_t)t);
            }
        }
        if (reboot_requested) {
            for (uint64_t end = board_now_us() + 20000; board_now_us() < end;) uart_poll(); /* reply out first */
            board_reboot();
        }
    }
}
