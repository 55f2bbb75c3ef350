/* Host reports. Three formats (AT+FORMAT): 0 text, 1 JSON lines, 2 binary frames.
 *
 * Binary frame (little-endian):
 *   off size field
 *   0   1    magic 0x40 '@'
 *   1   1    frame format version (REPORT_VERSION)
 *   2   1    type (FRAME_*)
 *   3   2    payload length n
 *   5   n    payload
 *   5+n 2    CRC-16/CCITT-FALSE over bytes 1..5+n-1 (version, type, length, payload)
 * Payloads are documented in docs/firmware.md next to the encoder functions below. */
#ifndef LOCAR_REPORT_H
#define LOCAR_REPORT_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "locar/at.h"

#define REPORT_VERSION 1
#define FRAME_MAGIC 0x40
#define FRAME_OVERHEAD 7
#define FRAME_MAX_PAYLOAD 512

enum {
    FRAME_REPLY = 0x01, /* command reply text, whole "\r\n" lines; a long reply spans several, the last ends in OK/ERROR */
    FRAME_RANGE = 0x02, /* range updates */
    FRAME_DROP = 0x03,  /* neighbour dropped */
    FRAME_BOOT = 0x04,  /* boot banner */
    FRAME_ERROR = 0x05, /* asynchronous error */
    FRAME_RANGE_PB = 0x06, /* range updates as length-delimited locar.v1.Envelope records (FORMAT 3) */
};

enum { RANGE_FLAG_INITIATOR = 0x01, RANGE_FLAG_DSTWR = 0x02 };
enum { DROP_TIMEOUT = 0, DROP_EVICTED = 1 };
/* asynchronous error codes (1 is reserved for UART overflow, which only the port sees: not emitted) */
enum { ERR_UART_OVERFLOW = 1, ERR_FLASH = 2, ERR_UWB = 3, ERR_TWR_REJECTED = 4 };

typedef struct {
    uint16_t peer;
    int32_t range_mm;
    int8_t rssi;
    uint8_t flags;
    uint32_t t_ms; /* when the range was measured, ms since boot */
} range_entry_t;

typedef struct {
    uint16_t id;
    uint8_t fw_major, fw_minor, fw_patch;
    uint8_t reset_reason;
    uint8_t settings_status;
    uint32_t t_ms;
} boot_info_t;

size_t frame_encode(uint8_t type, const uint8_t *payload, size_t len, uint8_t *out, size_t cap);

/* Incremental decoder (used by tests and by anyone reading the stream in C): feed bytes one at a time. */
typedef struct {
    uint8_t buf[FRAME_OVERHEAD + FRAME_MAX_PAYLOAD];
    size_t len;
    uint32_t crc_errors, resyncs;
} frame_decoder_t;
typedef struct {
    uint8_t type;
    uint16_t len;
    const uint8_t *payload;
} frame_t;
void frame_decoder_init(frame_decoder_t *d);
/* true when a frame completed; *out points into the decoder's buffer until the next feed */
bool frame_decoder_feed(frame_decoder_t *d, uint8_t byte, frame_t *out);

/* Payload builders: return the payload length. */
size_t payload_range(uint16_t self, uint32_t t_ms, const range_entry_t *e, size_t n, uint8_t *out, size_t cap);
size_t payload_boot(const boot_info_t *b, uint8_t *out, size_t cap);
size_t payload_drop(uint32_t t_ms, uint16_t peer, uint8_t reason, uint8_t *out, size_t cap);
size_t payload_error(uint32_t t_ms, uint8_t code, const char *text, uint8_t *out, size_t cap);

/* Text and JSON lines (each ends with "\r\n"). */
void text_range(textbuf_t *tb, bool json, uint16_t self, const range_entry_t *e);
void text_boot(textbuf_t *tb, bool json, const boot_info_t *b);
void text_drop(textbuf_t *tb, bool json, uint32_t t_ms, uint16_t peer, uint8_t reason);
void text_error(textbuf_t *tb, bool json, uint32_t t_ms, uint8_t code, const char *text);

const char *reset_reason_name(uint8_t reason);
const char *drop_reason_name(uint8_t reason);

#endif
