#include "locar/settings.h"

#include <string.h>

#include "locar/bytes.h"
#include "locar/crc.h"

void settings_defaults(settings_t *s, uint16_t default_id)
{
    memset(s, 0, sizeof *s);
    s->id = (default_id == 0 || default_id == 0xFFFF) ? 1 : default_id;
    s->bootmode = BOOTMODE_BLE_UWB;
    s->rate_ms = 100;
    s->channel = 5;
    s->txpower = 0;
    s->timeout_ms = 9000;
    s->streammode = 1;
    s->twrmode = 1;
    s->ledmode = 1;
    s->format = FORMAT_TEXT;
    s->antenna_delay = 16436;
    s->panid = 0xDECA;
    s->evict = EVICT_WEAKEST;
    s->rssi_threshold = -90;
}

const char *settings_validate(const settings_t *s)
{
    if (s->id == 0 || s->id == 0xFFFF) return "ID";
    if (s->bootmode > BOOTMODE_BLE_UWB) return "BOOTMODE";
    if (s->rate_ms != 0 && s->rate_ms != RATE_AUTO && (s->rate_ms < 10 || s->rate_ms > 10000)) return "RATE";
    if (!(s->channel >= 1 && s->channel <= 5) && s->channel != 7) return "CHANNEL";
    if (s->txpower > 1) return "TXPOWER";
    if (s->timeout_ms < 1000 || s->timeout_ms > 60000) return "TIMEOUT";
    if (s->streammode > 1) return "STREAMMODE";
    if (s->twrmode > 1) return "TWRMODE";
    if (s->ledmode > 2) return "LEDMODE";
    if (s->format > FORMAT_PROTOBUF) return "FORMAT";
    if (s->panid == 0xFFFF) return "PANID";
    if (s->evict > EVICT_NONE) return "EVICT";
    if (s->rssi_threshold > 0 || s->rssi_threshold < -120) return "RSSI";
    return NULL;
}

/* payload layout (24 bytes): id u16, bootmode u8, rate u16, channel u8, txpower u8, timeout u16,
 * streammode u8, twrmode u8, ledmode u8, format u8, antenna_delay u16, panid u16, evict u8,
 * rssi_threshold i8, 3 reserved zero bytes */
void settings_encode(const settings_t *s, uint32_t sequence, uint8_t out[SETTINGS_RECORD_SIZE])
{
    memset(out, 0, SETTINGS_RECORD_SIZE);
    put_u32(out, SETTINGS_MAGIC);
    put_u16(out + 4, SETTINGS_VERSION);
    put_u16(out + 6, SETTINGS_PAYLOAD_SIZE);
    put_u32(out + 8, sequence);
    uint8_t *p = out + 12;
    put_u16(p + 0, s->id);
    p[2] = s->bootmode;
    put_u16(p + 3, s->rate_ms);
    p[5] = s->channel;
    p[6] = s->txpower;
    put_u16(p + 7, s->timeout_ms);
    p[9] = s->streammode;
    p[10] = s->twrmode;
    p[11] = s->ledmode;
    p[12] = s->format;
    put_u16(p + 13, s->antenna_delay);
    put_u16(p + 15, s->panid);
    p[17] = s->evict;
    p[18] = (uint8_t)s->rssi_threshold;
    put_u32(out + 12 + SETTINGS_PAYLOAD_SIZE, crc32_ieee(out, 12 + SETTINGS_PAYLOAD_SIZE));
}

static bool all_erased(const uint8_t *rec, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (rec[i] != 0xFF) return false;
    return true;
}

settings_status_t settings_decode(const uint8_t rec[SETTINGS_RECORD_SIZE], settings_t *s, uint32_t *sequence)
{
    if (all_erased(rec, SETTINGS_RECORD_SIZE)) return SETTINGS_DEFAULT_EMPTY;
    if (get_u32(rec) != SETTINGS_MAGIC) return SETTINGS_DEFAULT_CORRUPT;
    if (get_u16(rec + 4) != SETTINGS_VERSION) return SETTINGS_DEFAULT_VERSION;
    if (get_u16(rec + 6) != SETTINGS_PAYLOAD_SIZE) return SETTINGS_DEFAULT_CORRUPT;
    if (get_u32(rec + 12 + SETTINGS_PAYLOAD_SIZE) != crc32_ieee(rec, 12 + SETTINGS_PAYLOAD_SIZE))
        return SETTINGS_DEFAULT_CORRUPT;
    const uint8_t *p = rec + 12;
    settings_t v;
    memset(&v, 0, sizeof v);
    v.id = get_u16(p);
    v.bootmode = p[2];
    v.rate_ms = get_u16(p + 3);
    v.channel = p[5];
    v.txpower = p[6];
    v.timeout_ms = get_u16(p + 7);
    v.streammode = p[9];
    v.twrmode = p[10];
    v.ledmode = p[11];
    v.format = p[12];
    v.antenna_delay = get_u16(p + 13);
    v.panid = get_u16(p + 15);
    v.evict = p[17];
    v.rssi_threshold = (int8_t)p[18];
    if (settings_validate(&v) != NULL) return SETTINGS_DEFAULT_INVALID;
    *s = v;
    *sequence = get_u32(rec + 8);
    return SETTINGS_LOADED;
}

/* the "worst" reason wins when both slots are unusable: corrupt beats version beats empty */
static settings_status_t worse(settings_status_t a, settings_status_t b)
{
    static const uint8_t rank[] = {[SETTINGS_LOADED] = 0, [SETTINGS_DEFAULT_EMPTY] = 1,
                                   [SETTINGS_DEFAULT_VERSION] = 2, [SETTINGS_DEFAULT_INVALID] = 3,
                                   [SETTINGS_DEFAULT_CORRUPT] = 4};
    return rank[a] >= rank[b] ? a : b;
}

settings_status_t settings_load(settings_store_t *st, const settings_flash_t *flash, uint16_t default_id)
{
    uint8_t rec[SETTINGS_RECORD_SIZE];
    settings_t candidate[2];
    uint32_t seq[2] = {0, 0};
    settings_status_t status[2];
    for (int slot = 0; slot < 2; slot++) {
        if (!flash->read(flash->ctx, (uint32_t)slot * SETTINGS_SLOT_SIZE, rec, sizeof rec))
            status[slot] = SETTINGS_DEFAULT_CORRUPT;
        else
            status[slot] = settings_decode(rec, &candidate[slot], &seq[slot]);
    }
    int best = -1;
    for (int slot = 0; slot < 2; slot++) {
        if (status[slot] != SETTINGS_LOADED) continue;
        /* sequence comparison tolerant of wrap-around */
        if (best < 0 || (int32_t)(seq[slot] - seq[best]) > 0) best = slot;
    }
    if (best >= 0) {
        st->values = candidate[best];
        st->sequence = seq[best];
        st->slot = (uint8_t)best;
        st->status = SETTINGS_LOADED;
    } else {
        settings_defaults(&st->values, default_id);
        st->sequence = 0;
        st->slot = 1; /* so the first save goes to slot 0 */
        st->status = worse(status[0], status[1]);
    }
    return st->status;
}

bool settings_save(settings_store_t *st, const settings_flash_t *flash)
{
    uint8_t rec[SETTINGS_RECORD_SIZE];
    uint8_t slot = (uint8_t)(st->slot ^ 1u);
    settings_encode(&st->values, st->sequence + 1, rec);
    if (!flash->erase_write(flash->ctx, (uint32_t)slot * SETTINGS_SLOT_SIZE, rec, sizeof rec)) return false;
    st->sequence++;
    st->slot = slot;
    return true;
}

const char *settings_status_name(settings_status_t status)
{
    switch (status) {
    case SETTINGS_LOADED: return "loaded";
    case SETTINGS_DEFAULT_EMPTY: return "defaults-empty";
    case SETTINGS_DEFAULT_CORRUPT: return "defaults-corrupt";
    case SETTINGS_DEFAULT_VERSION: return "defaults-version";
    case SETTINGS_DEFAULT_INVALID: return "defaults-invalid";
    }
    return "unknown";
}
