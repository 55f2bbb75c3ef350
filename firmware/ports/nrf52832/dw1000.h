/* DW1000 UWB transceiver driver, written from the DW1000 User Manual register map (v2.x):
 * SPI transactions, reset, LDE microcode load, channel/PRF/data-rate configuration, immediate and
 * delayed TX, RX with timestamps. Polled (no interrupt line): dw1000_poll is called from the main loop.
 * The chip's antenna delay registers are left at 0: the core compensates (twr.h), so the timestamps
 * reported here are raw. */
#ifndef LOCAR_DW1000_H
#define LOCAR_DW1000_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define DW1000_DEVICE_ID 0xDECA0130u
#define DW1000_RX_MAX 128

typedef struct {
    bool tx_done;
    uint64_t tx_time;
    bool rx_ok;
    uint64_t rx_time;
    uint8_t frame[DW1000_RX_MAX];
    size_t len;
} dw1000_event_t;

/* Hard reset, checks the device id, loads the LDE microcode and configures the radio.
 * channel 1,2,3,4,5,7 at 16 MHz PRF, 6.8 Mbps, preamble 128. Returns false if the id does not match. */
bool dw1000_start(uint8_t channel, bool boosted_power, uint16_t panid, uint16_t short_addr);
void dw1000_stop(void); /* receiver off, chip held in reset */
uint32_t dw1000_read_device_id(void);
uint64_t dw1000_time(void);
void dw1000_rx_enable(bool on);
/* at = 0: transmit now; else at the 40-bit device time (low 9 bits ignored). false when late. */
bool dw1000_tx(const uint8_t *frame, size_t len, uint64_t at);
/* Reports at most one event per call. */
bool dw1000_poll(dw1000_event_t *ev);

#endif
