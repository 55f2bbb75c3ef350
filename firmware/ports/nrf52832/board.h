/* Register-level drivers for the DWM1001 board: clocks, RTC time base, GPIO/LEDs, UARTE0, SPIM1,
 * RNG, NVMC flash pages. */
#ifndef LOCAR_BOARD_H
#define LOCAR_BOARD_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

void board_init(void);
uint64_t board_now_us(void);
void board_led(uint8_t led, bool on);
uint32_t board_random(void);
uint8_t board_reset_reason(void); /* reset_reason_t */
void board_reboot(void) __attribute__((noreturn));
uint16_t board_device_id16(void);
void board_device_address(uint8_t addr[6]); /* BLE random static address from FICR */

/* UART: buffered, interrupt-driven receive, DMA transmit; 8N1 at UART_BAUD, no flow control */
#define UART_BAUD 115200u
#define UART_TX_RING 2048u /* holds UART_TX_RING - 1 bytes */
#define UART_TX_CHUNK 64u  /* bytes per DMA transfer out of the ring */
void uart_init(void);
size_t uart_write(const uint8_t *data, size_t len); /* returns bytes queued (all that fit in the ring) */
size_t uart_read(uint8_t *buf, size_t cap);
void uart_poll(void);
uint32_t uart_rx_dropped(void); /* bytes received since boot on a full receive ring, lost */

/* SPI master to the DW1000: full duplex transfer with chip select */
void spim_init(uint32_t frequency);
void spim_set_frequency(uint32_t frequency);
void spim_transfer(const uint8_t *tx, size_t tx_len, uint8_t *rx, size_t rx_len);

/* Flash: the 2 settings pages at __settings_start */
bool flash_read(uint32_t offset, void *buf, size_t len);
bool flash_erase_write(uint32_t offset, const void *buf, size_t len);

void delay_us(uint32_t us);
/* watchdog: resets the chip unless fed within timeout_ms (reset reason "watchdog" in the banner) */
void watchdog_start(uint32_t timeout_ms);
void watchdog_feed(void);
#endif
