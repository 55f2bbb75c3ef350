/* One LocAR node: the application that ties the core modules together. All state lives in
 * locar_node_t (no globals), so a host simulation can run many nodes in one process.
 * The port delivers events through the locar_node_on_* functions, one at a time. */
#ifndef LOCAR_NODE_H
#define LOCAR_NODE_H
#include <stdbool.h>
#include <stdint.h>

#include "locar/at.h"
#include "locar/hal.h"
#include "locar/neighbors.h"
#include "locar/power.h"
#include "locar/report.h"
#include "locar/sched.h"
#include "locar/settings.h"
#include "locar/twr.h"

#define FW_VERSION_MAJOR 0
#define FW_VERSION_MINOR 1
#define FW_VERSION_PATCH 0
#define TWR_REPLY_DELAY_US 1500u
#define REPORT_PERIOD_MS 100u
#define HOUSEKEEPING_PERIOD_MS 1000u
#define RSSI_SORT_PERIOD_MS 5000u
#define BLE_ADV_INTERVAL_MS 200u
#define REPLY_MAX 2048

typedef enum {
    TWR_IDLE = 0,
    TWR_I_POLL_SENT,   /* initiator: poll queued, waiting for its TX timestamp / the response */
    TWR_I_FINAL_SENT,  /* initiator: final queued, waiting for the report */
    TWR_R_RESP_SENT,   /* responder: response queued, waiting for the final (DS) or report (SS) */
    TWR_R_REPORT_SENT, /* responder: report queued */
} twr_phase_t;

typedef enum { TX_NONE = 0, TX_POLL, TX_RESPONSE, TX_FINAL, TX_REPORT } tx_kind_t;

typedef struct {
    twr_phase_t phase;
    uint16_t peer;
    uint8_t seq;
    uint8_t mode; /* 0 SS, 1 DS */
    bool tx_stamped;
    uint64_t poll_tx, resp_rx, final_tx; /* initiator */
    uint64_t poll_rx, resp_tx;           /* responder */
} twr_session_t;

typedef struct {
    uint32_t polls, ranges_initiator, ranges_responder, failures, timeouts, deferrals, busy_ignored;
    uint32_t rejected, rx_bad_frames, rx_foreign, tx_errors, responded, uart_bad_lines, adverts;
    uint32_t evictions;
} node_stats_t;

typedef struct locar_node {
    const locar_hal_t *hal;
    settings_store_t store;
    settings_flash_t flash;
    uint16_t default_id;
    reset_reason_t reset_reason;
    at_line_t line;
    neighbor_table_t nt;
    sched_t sched;
    power_t power;
    bool ble_on;
    bool uwb_wish;
    bool uwb_powered;
    bool scanning;
    bool reboot_requested;
    bool polling; /* TIMER_POLL armed */
    bool adv_valid;
    uint8_t adv_last[16];
    uint32_t wake_until_ms;
    uint32_t last_sort_ms;
    uint64_t last_foreign_us;
    uint8_t next_seq;
    twr_session_t ini; /* as initiator */
    twr_session_t rsp; /* as responder */
    tx_kind_t tx_pending;
    range_entry_t pending[NT_CAPACITY];
    uint8_t npending;
    uint64_t pb_sequence;
    uint32_t last_reject_report_ms;
    bool any_update;
    node_stats_t stats;
    char reply[REPLY_MAX];
    uint8_t out[FRAME_OVERHEAD + FRAME_MAX_PAYLOAD];
} locar_node_t;

/* Boots the node: loads settings, prints the boot banner, starts the radios per BOOTMODE. */
void locar_node_init(locar_node_t *node, const locar_hal_t *hal, reset_reason_t reason, uint16_t default_id);
void locar_node_on_uart_rx(locar_node_t *node, const uint8_t *data, size_t len);
void locar_node_on_timer(locar_node_t *node, locar_timer_t timer);
void locar_node_on_uwb_rx(locar_node_t *node, const uint8_t *frame, size_t len, uint64_t rx_time);
void locar_node_on_uwb_tx_done(locar_node_t *node, uint64_t tx_time);
void locar_node_on_ble_advert(locar_node_t *node, const uint8_t *payload, size_t len, int8_t rssi);
/* Executes one command line and writes the reply (text) into node->reply; returns true when it ended in OK. */
bool locar_node_execute(locar_node_t *node, const char *line);
uint32_t locar_node_period_ms(const locar_node_t *node);

#endif
