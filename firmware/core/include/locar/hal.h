/* Hardware abstraction: everything the portable core needs from a board, as one table of function
 * pointers plus a context. A port fills it in (host simulation, nRF52832); the core never includes
 * a vendor header. All calls are made from the node's single event context (no reentrancy).
 *
 * Events flow the other way: the port calls the locar_node_on_* functions in node.h. */
#ifndef LOCAR_HAL_H
#define LOCAR_HAL_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define UWB_TX_NOW UINT64_MAX

typedef enum {
    RESET_POWER_ON = 0,
    RESET_SOFTWARE = 1, /* AT+REBOOT or AT+RESET */
    RESET_WATCHDOG = 2,
    RESET_PIN = 3,
    RESET_LOCKUP = 4,
    RESET_OTHER = 5,
} reset_reason_t;

typedef enum {
    TIMER_POLL = 0,       /* next ranging attempt (scheduler) */
    TIMER_TWR_TIMEOUT,    /* initiator waiting for response/report */
    TIMER_RESP_TIMEOUT,   /* responder waiting for final */
    TIMER_HOUSEKEEPING,   /* 1 s: eviction, RSSI sort, power state */
    TIMER_REPORT,         /* periodic range reports */
    TIMER_SCAN,           /* idle-state scan duty cycle */
    TIMER_COUNT
} locar_timer_t;

typedef struct {
    uint8_t channel;
    uint8_t txpower;
    uint16_t panid;
    uint16_t short_addr;
} uwb_config_t;

typedef struct locar_hal {
    void *ctx;
    /* clock: microseconds since boot, monotonic */
    uint64_t (*now_us)(void *ctx);
    /* one-shot timers; setting an armed timer re-arms it */
    void (*timer_start)(void *ctx, locar_timer_t timer, uint32_t delay_us);
    void (*timer_stop)(void *ctx, locar_timer_t timer);
    /* UART to the host: the port buffers; may drop what it cannot send in bounded time (counted) */
    void (*uart_write)(void *ctx, const uint8_t *data, size_t len);
    /* bytes uart_write dropped since boot (AT+STATUS and AT+COUNTERS uart_dropped); NULL: never drops */
    uint32_t (*uart_dropped)(void *ctx);
    /* bytes from the host the port lost since boot before the node saw them, e.g. on a full receive
     * buffer (AT+COUNTERS uart_rx_dropped); NULL for a port that never loses any */
    uint32_t (*uart_rx_dropped)(void *ctx);
    /* settings flash: two SETTINGS_SLOT_SIZE slots */
    bool (*flash_read)(void *ctx, uint32_t offset, void *buf, size_t len);
    bool (*flash_erase_write)(void *ctx, uint32_t offset, const void *buf, size_t len);
    void (*led_set)(void *ctx, uint8_t led, bool on);
    uint32_t (*rng)(void *ctx);
    void (*reboot)(void *ctx); /* does not return on hardware; the host port re-initialises the node */
    /* UWB (DW1000-like): power on/off applies config; rx on/off; 40-bit device time */
    bool (*uwb_power)(void *ctx, bool on, const uwb_config_t *config);
    void (*uwb_rx_enable)(void *ctx, bool on);
    uint64_t (*uwb_time)(void *ctx);
    /* transmit frame (including 2 FCS bytes) now or at a 40-bit device time (low 9 bits ignored);
     * returns false when the time has already passed or the radio is off. On success the port later
     * calls locar_node_on_uwb_tx_done with the raw TX timestamp; RX resumes if it was enabled. */
    bool (*uwb_tx)(void *ctx, const uint8_t *frame, size_t len, uint64_t at_time);
    /* BLE: advertise payload (AD structures) every interval_ms (+ 0..10 ms random delay); len 0 stops */
    void (*ble_advertise)(void *ctx, const uint8_t *payload, size_t len, uint32_t interval_ms);
    void (*ble_scan)(void *ctx, bool on);
    /* initiator receive timeout for one exchange step; ports with transport jitter use more */
    uint32_t twr_step_timeout_us;
} locar_hal_t;

#endif
