/* Prints the protobuf range envelopes of a few fixed inputs as hex, one per line, for
 * test_pb_contract.py to compare byte for byte with the Python protobuf runtime. */
#include <stdio.h>

#include "locar/pbenc.h"

int main(void)
{
    const struct {
        uint16_t self;
        uint64_t seq;
        uint32_t report_ms;
        range_entry_t e;
    } cases[] = {
        {1, 5, 1600, {.peer = 2, .range_mm = 3012, .rssi = -69, .flags = RANGE_FLAG_INITIATOR | RANGE_FLAG_DSTWR, .t_ms = 1500}},
        {513, 1, 0, {.peer = 65534, .range_mm = -45, .rssi = -128, .flags = RANGE_FLAG_DSTWR, .t_ms = 0}},
        {7, 300, 4000000000u, {.peer = 9, .range_mm = 99999, .rssi = 0, .flags = 0, .t_ms = 3999999999u}},
        {7, 0, 12, {.peer = 8, .range_mm = 0, .rssi = -90, .flags = RANGE_FLAG_INITIATOR, .t_ms = 11}},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        uint8_t out[128];
        size_t n = pb_range_envelope(cases[i].self, cases[i].seq, cases[i].report_ms, &cases[i].e, out, sizeof out);
        if (!n) return 1;
        for (size_t k = 0; k < n; k++) printf("%02x", out[k]);
        printf("\n");
    }
    return 0;
}
