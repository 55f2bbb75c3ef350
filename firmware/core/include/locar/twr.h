/* Two-way ranging: 802.15.4 frames and the time-of-flight arithmetic.
 *
 * Frame (all little-endian), IEEE 802.15.4-2011 data frame, short addresses, PAN id compression:
 *   off size field
 *   0   2    frame control 0x8841 (bytes 41 88): data, PAN id compressed, dst+src short, version 0
 *   2   1    sequence number (the exchange id: poll, response, final and report share it)
 *   3   2    destination PAN id
 *   5   2    destination short address
 *   7   2    source short address
 *   9   1    LocAR function code (TWR_FC_*)
 *   10  n    function payload
 *   10+n 2   FCS, CRC-16/KERMIT over bytes 0..10+n-1 (the DW1000 computes it on TX and checks on RX)
 *
 * Payloads: POLL: u8 twr mode (0 SS, 1 DS). RESPONSE: in SS mode u40 poll_rx, u40 resp_tx (responder,
 * antenna-compensated), else empty. FINAL: u40 poll_tx, u40 resp_rx, u40 final_tx (initiator,
 * antenna-compensated). REPORT: i32 distance in mm (the result, sent back to the other side).
 */
#ifndef LOCAR_TWR_H
#define LOCAR_TWR_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define DW_TIME_MASK 0xFFFFFFFFFFull          /* 40-bit counter */
#define DW_TIME_UNIT_S (1.0 / (128.0 * 499.2e6)) /* ~15.65 ps */
#define DW_TICKS_PER_US 63897.6
#define DW_DELAYED_TX_MASK (~(uint64_t)0x1FF) /* the DW1000 ignores the low 9 bits of a delayed TX time */
#define SPEED_OF_LIGHT_AIR 299702547.0        /* m/s */

#define TWR_FC_POLL 0xA1
#define TWR_FC_RESPONSE 0xA2
#define TWR_FC_FINAL 0xA3
#define TWR_FC_REPORT 0xA4

#define TWR_HEADER_SIZE 10
#define TWR_FRAME_MAX 32
#define TWR_MIN_RANGE_MM (-5000)
#define TWR_MAX_RANGE_MM 100000
/* Any DS-TWR interval beyond this is impossible for our reply delays (and would hint at a 40-bit
 * wrap confusion); it also bounds the products below int64. */
#define TWR_MAX_INTERVAL_TICKS ((uint64_t)(50000.0 * DW_TICKS_PER_US)) /* 50 ms */

typedef struct {
    uint8_t seq;
    uint16_t panid;
    uint16_t dst;
    uint16_t src;
    uint8_t function;
    uint8_t mode;                     /* POLL */
    bool has_times;                   /* RESPONSE in SS mode */
    uint64_t t1, t2, t3;              /* RESPONSE: poll_rx, resp_tx; FINAL: poll_tx, resp_rx, final_tx */
    int32_t distance_mm;              /* REPORT */
} twr_msg_t;

typedef enum {
    TWR_DECODE_OK = 0,
    TWR_DECODE_SHORT,
    TWR_DECODE_FCS,
    TWR_DECODE_NOT_DATA,  /* not a data frame with our addressing mode */
    TWR_DECODE_FUNCTION,  /* unknown function code */
    TWR_DECODE_LENGTH,    /* payload length does not match the function */
} twr_decode_status_t;

/* Returns the frame length including the FCS, or 0 if cap is too small. */
size_t twr_encode(const twr_msg_t *msg, uint8_t *buf, size_t cap);
twr_decode_status_t twr_decode(const uint8_t *buf, size_t len, twr_msg_t *msg);

static inline uint64_t dw_add(uint64_t a, uint64_t b) { return (a + b) & DW_TIME_MASK; }
/* a - b modulo 2^40: the interval from b to a, correct across one wrap-around */
static inline uint64_t dw_sub(uint64_t a, uint64_t b) { return (a - b) & DW_TIME_MASK; }
/* raw timestamps -> antenna-compensated (the RMARKER at the antenna) */
static inline uint64_t dw_tx_compensate(uint64_t raw, uint16_t delay) { return dw_add(raw, delay); }
static inline uint64_t dw_rx_compensate(uint64_t raw, uint16_t delay) { return dw_sub(raw, delay); }

typedef struct {
    uint64_t poll_tx, resp_rx, final_tx; /* initiator clock, compensated */
    uint64_t poll_rx, resp_tx, final_rx; /* responder clock, compensated */
} twr_ds_times_t;

typedef enum {
    TWR_OK = 0,
    TWR_ERR_INTERVAL,    /* an interval is longer than TWR_MAX_INTERVAL_TICKS */
    TWR_ERR_IMPOSSIBLE,  /* a reply time is longer than the round trip containing it */
    TWR_ERR_RANGE,       /* distance outside [TWR_MIN_RANGE_MM, TWR_MAX_RANGE_MM] */
} twr_result_t;

/* Asymmetric DS-TWR: tof = (Ra*Rb - Da*Db) / (Ra + Rb + Da + Db). */
twr_result_t twr_ds_distance(const twr_ds_times_t *t, int32_t *distance_mm);
/* SS-TWR: tof = (Ra - Db) / 2 (sensitive to the clock offset; kept for TWRMODE 0). */
twr_result_t twr_ss_distance(uint64_t poll_tx, uint64_t resp_rx, uint64_t poll_rx, uint64_t resp_tx,
                             int32_t *distance_mm);
const char *twr_result_name(twr_result_t r);

#endif
