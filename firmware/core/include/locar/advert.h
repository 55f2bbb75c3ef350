/* BLE advertisement payload (AD structures, what goes after AdvA in an ADV_NONCONN_IND PDU):
 *   02 01 06                         flags: LE general discoverable, BR/EDR not supported
 *   0B FF FF FF 4C 01 ii ii ff pp pp manufacturer data: company 0xFFFF (test id), 'L', version 1,
 *                                    u16 node id, u8 flags (ADV_FLAG_*), u16 PAN id
 */
#ifndef LOCAR_ADVERT_H
#define LOCAR_ADVERT_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define ADV_PAYLOAD_LEN 15
#define ADV_VERSION 1
enum { ADV_FLAG_WANTS_RANGING = 0x01, ADV_FLAG_UWB_ON = 0x02, ADV_FLAG_LISTEN_ONLY = 0x04 };

typedef struct {
    uint16_t id;
    uint8_t flags;
    uint16_t panid;
} advert_t;

size_t advert_build(const advert_t *a, uint8_t *out, size_t cap);
/* false when the payload holds no well-formed LocAR manufacturer record */
bool advert_parse(const uint8_t *payload, size_t len, advert_t *out);

#endif
