/* Persistent settings: a versioned, CRC-protected record stored in two flash slots (A/B).
 *
 * Each save writes the slot not holding the newest valid record, with a sequence number one higher,
 * so a power cut during a write leaves the previous record intact. Loading picks the valid record with
 * the highest sequence number; if neither slot is valid the defaults are used and the reason is kept
 * for the boot banner. Layout of one record (little-endian, SETTINGS_RECORD_SIZE bytes):
 *
 *   off size field
 *   0   4    magic 0x5241434C ("LCAR")
 *   4   2    record version (SETTINGS_VERSION)
 *   6   2    payload length (SETTINGS_PAYLOAD_SIZE)
 *   8   4    sequence number
 *   12  n    payload (see settings_encode)
 *   12+n 4   CRC-32 over bytes 0..12+n-1
 */
#ifndef LOCAR_SETTINGS_H
#define LOCAR_SETTINGS_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define SETTINGS_MAGIC 0x5241434Cu
#define SETTINGS_VERSION 1
#define SETTINGS_PAYLOAD_SIZE 24
#define SETTINGS_RECORD_SIZE (12 + SETTINGS_PAYLOAD_SIZE + 4)
#define SETTINGS_SLOT_SIZE 4096 /* one nRF52 flash page per slot */

typedef enum { BOOTMODE_OFF = 0, BOOTMODE_BLE = 1, BOOTMODE_BLE_UWB = 2 } bootmode_t;
typedef enum { FORMAT_TEXT = 0, FORMAT_JSON = 1, FORMAT_BINARY = 2, FORMAT_PROTOBUF = 3 } report_format_t;
typedef enum { EVICT_WEAKEST = 0, EVICT_OLDEST = 1, EVICT_NONE = 2 } evict_scheme_t;

#define RATE_AUTO 0xFFFF /* AT+RATE AUTO: T_UWB from the density table */

typedef struct {
    uint16_t id;             /* 16-bit UWB short address, 1..0xFFFE */
    uint8_t bootmode;        /* bootmode_t */
    uint16_t rate_ms;        /* T_UWB; 0 = listen only; RATE_AUTO */
    uint8_t channel;         /* 1,2,3,4,5,7 */
    uint8_t txpower;         /* 0 normal, 1 boosted */
    uint16_t timeout_ms;     /* neighbour eviction and wake timeout */
    uint8_t streammode;      /* 0 all neighbours, 1 only updated */
    uint8_t twrmode;         /* 0 SS-TWR, 1 DS-TWR */
    uint8_t ledmode;         /* 0 off, 1 status, 2 ranging activity */
    uint8_t format;          /* report_format_t */
    uint16_t antenna_delay;  /* DW1000 time units, applied to TX and RX each */
    uint16_t panid;
    uint8_t evict;           /* evict_scheme_t */
    int8_t rssi_threshold;   /* dBm; weaker advertisements are ignored */
} settings_t;

typedef enum {
    SETTINGS_LOADED = 0,       /* a valid record was found */
    SETTINGS_DEFAULT_EMPTY,    /* flash was erased: first boot */
    SETTINGS_DEFAULT_CORRUPT,  /* a record was present but its CRC/magic/length failed */
    SETTINGS_DEFAULT_VERSION,  /* a record of an unknown version was present */
    SETTINGS_DEFAULT_INVALID,  /* CRC fine but a field out of range */
} settings_status_t;

typedef struct {
    void *ctx;
    /* read len bytes at offset from the settings area (2 slots of SETTINGS_SLOT_SIZE) */
    bool (*read)(void *ctx, uint32_t offset, void *buf, size_t len);
    /* erase the slot starting at offset and program len bytes */
    bool (*erase_write)(void *ctx, uint32_t offset, const void *buf, size_t len);
} settings_flash_t;

typedef struct {
    settings_t values;
    uint32_t sequence;  /* of the record last loaded or saved */
    uint8_t slot;       /* slot of that record */
    settings_status_t status;
} settings_store_t;

void settings_defaults(settings_t *s, uint16_t default_id);
/* Returns NULL when valid, else the name of the first field out of range. */
const char *settings_validate(const settings_t *s);
void settings_encode(const settings_t *s, uint32_t sequence, uint8_t out[SETTINGS_RECORD_SIZE]);
/* Returns SETTINGS_LOADED and fills *s and *sequence when the record is valid. */
settings_status_t settings_decode(const uint8_t rec[SETTINGS_RECORD_SIZE], settings_t *s, uint32_t *sequence);

settings_status_t settings_load(settings_store_t *st, const settings_flash_t *flash, uint16_t default_id);
bool settings_save(settings_store_t *st, const settings_flash_t *flash);
const char *settings_status_name(settings_status_t status);

#endif
