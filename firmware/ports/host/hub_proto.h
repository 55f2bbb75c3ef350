/* Messages between node processes and the air hub, one per SOCK_SEQPACKET datagram on a Unix socket.
 * Every message is a hub_msg_t (fixed size, host byte order: both ends run on the same machine).
 * A Python client (e.g. a test moving a node) packs it with struct format HUB_MSG_PYFORMAT. */
#ifndef LOCAR_HUB_PROTO_H
#define LOCAR_HUB_PROTO_H
#include <stdint.h>

enum {
    HUB_HELLO = 1,     /* node -> hub: id, pos, drift_ppb, clock_offset */
    HUB_WELCOME = 2,   /* hub -> node: ts = hub epoch (CLOCK_MONOTONIC ns) */
    HUB_UWB_POWER = 3, /* node -> hub: flag = on */
    HUB_UWB_RXON = 4,  /* node -> hub: flag = on */
    HUB_UWB_TX = 5,    /* node -> hub: ts = 40-bit TX time or UINT64_MAX for now, data[len] = frame */
    HUB_UWB_TXDONE = 6,/* hub -> node: ts = raw TX timestamp */
    HUB_UWB_RX = 7,    /* hub -> node: ts = raw RX timestamp, data[len] = frame */
    HUB_BLE_ADV = 8,   /* node -> hub: data[len] = advertisement payload (sent once per advertising event) */
    HUB_BLE_SCAN = 9,  /* node -> hub: flag = on */
    HUB_BLE_RX = 10,   /* hub -> node: rssi, data[len] */
    HUB_MOVE = 11,     /* anyone -> hub: node id moves to pos */
};

typedef struct {
    uint8_t type;
    uint8_t len;
    uint8_t flag;
    int8_t rssi;
    uint16_t id;
    uint16_t reserved;
    uint64_t ts;
    double pos[3];
    int64_t drift_ppb;
    uint64_t clock_offset;
    uint8_t data[64];
} hub_msg_t;

/* Python: struct.Struct(HUB_MSG_PYFORMAT) packs the same 120 bytes */
#define HUB_MSG_PYFORMAT "=BBBbHHQ3dqQ64s"

#endif
