#include "locar/advert.h"

#include "locar/bytes.h"

size_t advert_build(const advert_t *a, uint8_t *out, size_t cap)
{
    if (cap < ADV_PAYLOAD_LEN) return 0;
    const uint8_t head[] = {0x02, 0x01, 0x06, 0x0B, 0xFF, 0xFF, 0xFF, 'L', ADV_VERSION};
    for (size_t i = 0; i < sizeof head; i++) out[i] = head[i];
    put_u16(out + 9, a->id);
    out[11] = a->flags;
    put_u16(out + 12, a->panid);
    out[14] = 0; /* reserved */
    return ADV_PAYLOAD_LEN;
}

bool advert_parse(const uint8_t *payload, size_t len, advert_t *out)
{
    size_t i = 0;
    while (i < len) {
        uint8_t n = payload[i];
        if (n == 0 || i + 1 + n > len) return false;
        const uint8_t *ad = payload + i + 1;
        if (ad[0] == 0xFF && n >= 10 && ad[1] == 0xFF && ad[2] == 0xFF && ad[3] == 'L' && ad[4] == ADV_VERSION) {
            out->id = get_u16(ad + 5);
            out->flags = ad[7];
            out->panid = get_u16(ad + 8);
            return true;
        }
        i += 1u + n;
    }
    return false;
}
