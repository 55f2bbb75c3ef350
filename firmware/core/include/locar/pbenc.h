/* The contract as the binary payload: range updates encoded as protobuf `locar.v1.Envelope` messages
 * (proto/locar/v1/envelope.proto) carrying a `locar.v1.RangeSample`, written with a small bounded
 * wire-format writer (no nanopb runtime, no allocation). Field values:
 *   Envelope.sender_id   = the board's id in decimal ("513")
 *   Envelope.sequence    = per-boot counter of range envelopes, starting at 1
 *   Envelope.sent_time_s = report time, seconds since boot (board clock)
 *   RangeSample.initiator_id / responder_id = decimal board ids (who polled / who answered)
 *   RangeSample.time_s   = measurement time, seconds since boot (board clock: the driver maps it to the
 *                          session clock, as the contract asks)
 *   RangeSample.distance_m, RangeSample.rssi_dbm (BLE RSSI of the peer, absent when unknown)
 * Default-valued fields are omitted exactly as the reference protobuf serializer omits them, so the
 * bytes equal Python's SerializeToString() for the same message (checked by ctest pb_contract). */
#ifndef LOCAR_PBENC_H
#define LOCAR_PBENC_H
#include <stddef.h>
#include <stdint.h>

#include "locar/report.h"

/* Returns the Envelope length, 0 when cap is too small. */
size_t pb_range_envelope(uint16_t self, uint64_t sequence, uint32_t report_ms, const range_entry_t *e,
                         uint8_t *out, size_t cap);
/* Appends varint(len) + the envelope (a length-delimited record, as in locar.io.pblog logs). */
size_t pb_range_record(uint16_t self, uint64_t sequence, uint32_t report_ms, const range_entry_t *e, uint8_t *out,
                       size_t cap);

#endif
