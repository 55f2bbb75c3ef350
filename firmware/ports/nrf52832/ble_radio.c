#include "ble_radio.h"

#include <string.h>

#include "nrf52.h"

#define ADV_NONCONN_IND 0x2
#define ADV_IND 0x0
#define ADV_SCAN_IND 0x6
#define TXADD_RANDOM 0x40

static uint8_t adv_address[6];
static uint8_t tx_pdu[2 + 37];
static uint8_t rx_pdu[2 + 37 + 3];
static size_t adv_len;
static uint32_t adv_interval_ms;
static uint64_t next_adv_us;
static bool scan_on, rx_running;
static uint8_t scan_channel = 37;
static uint64_t next_hop_us;

static uint32_t frequency_of(uint8_t ch) { return ch == 37 ? 2 : ch == 38 ? 26 : 80; } /* MHz above 2400 */

static void tune(uint8_t ch)
{
    RADIO_FREQUENCY = frequency_of(ch);
    RADIO_DATAWHITEIV = ch;
}

static void radio_disable(void)
{
    RADIO_SHORTS = 0;
    RADIO_EVENTS_DISABLED = 0;
    RADIO_TASKS_DISABLE = 1;
    while (!RADIO_EVENTS_DISABLED) {
    }
    RADIO_EVENTS_DISABLED = 0;
    rx_running = false;
}

void ble_init(const uint8_t address[6])
{
    memcpy(adv_address, address, 6);
    RADIO_MODE = RADIO_MODE_BLE_1MBIT;
    RADIO_TXPOWER = 0;                              /* 0 dBm */
    RADIO_PCNF0 = (1u << 8) | 8u;                   /* S0 1 byte, LENGTH 8 bits, no S1 */
    RADIO_PCNF1 = 37u | (3u << 16) | (1u << 25);    /* MAXLEN 37, 3-byte base address, whitening */
    RADIO_BASE0 = 0x89BED600u;                      /* access address 0x8E89BED6 */
    RADIO_PREFIX0 = 0x8Eu;
    RADIO_TXADDRESS = 0;
    RADIO_RXADDRESSES = 1;
    RADIO_CRCCNF = 3u | (1u << 8);                  /* 3 bytes, skip the address */
    RADIO_CRCPOLY = 0x00065Bu;
    RADIO_CRCINIT = 0x555555u;
}

void ble_set_advert(const uint8_t *ad, size_t len, uint32_t interval_ms, uint64_t now_us)
{
    if (len > 31) len = 31;
    adv_len = len;
    adv_interval_ms = interval_ms;
    tx_pdu[0] = ADV_NONCONN_IND | TXADD_RANDOM;
    tx_pdu[1] = (uint8_t)(6 + len);
    memcpy(tx_pdu + 2, adv_address, 6);
    if (len) memcpy(tx_pdu + 8, ad, len);
    next_adv_us = now_us;
}

void ble_set_scan(bool on)
{
    scan_on = on;
    if (!on && rx_running) radio_disable();
}

static void advertise(void)
{
    if (rx_running) radio_disable();
    const uint8_t channels[3] = {37, 38, 39};
    for (int i = 0; i < 3; i++) {
        tune(channels[i]);
        RADIO_PACKETPTR = (uint32_t)(uintptr_t)tx_pdu;
        RADIO_SHORTS = RADIO_SHORTS_READY_START | RADIO_SHORTS_END_DISABLE;
        RADIO_EVENTS_DISABLED = 0;
        RADIO_TASKS_TXEN = 1;
        while (!RADIO_EVENTS_DISABLED) {
        }
        RADIO_EVENTS_DISABLED = 0;
    }
    RADIO_SHORTS = 0;
}

static void start_rx(void)
{
    tune(scan_channel);
    RADIO_PACKETPTR = (uint32_t)(uintptr_t)rx_pdu;
    RADIO_SHORTS = RADIO_SHORTS_READY_START | RADIO_SHORTS_END_DISABLE | RADIO_SHORTS_ADDRESS_RSSISTART;
    RADIO_EVENTS_DISABLED = 0;
    RADIO_EVENTS_END = 0;
    RADIO_TASKS_RXEN = 1;
    rx_running = true;
}

void ble_poll(uint64_t now_us, uint32_t (*random)(void), ble_advert_cb cb)
{
    if (adv_len && now_us >= next_adv_us) {
        advertise();
        next_adv_us = now_us + adv_interval_ms * 1000u + random() % 10000u; /* advDelay 0..10 ms */
    }
    if (!scan_on) return;
    if (rx_running && RADIO_EVENTS_DISABLED) { /* a packet ended (END -> DISABLE short) */
        RADIO_EVENTS_DISABLED = 0;
        rx_running = false;
        uint8_t type = rx_pdu[0] & 0x0F;
        uint8_t len = rx_pdu[1];
        if (RADIO_CRCSTATUS == 1 && len >= 6 && len <= 37 &&
            (type == ADV_NONCONN_IND || type == ADV_IND || type == ADV_SCAN_IND))
            cb(rx_pdu + 2 + 6, (size_t)len - 6, (int8_t)-(int)(RADIO_RSSISAMPLE & 0x7F));
    }
    if (now_us >= next_hop_us) { /* hop channels so all three advertising channels get heard */
        if (rx_running) radio_disable();
        scan_channel = scan_channel == 39 ? 37 : (uint8_t)(scan_channel + 1);
        next_hop_us = now_us + 30000u;
    }
    if (!rx_running) start_rx();
}
