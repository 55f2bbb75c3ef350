/* BLE advertising and passive scanning on the nRF52832 RADIO peripheral, without a BLE stack:
 * non-connectable undirected advertisements (ADV_NONCONN_IND) on channels 37/38/39 and a receiver that
 * hops between the three advertising channels. No connections, no GATT (that needs a stack). */
#ifndef LOCAR_BLE_RADIO_H
#define LOCAR_BLE_RADIO_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef void (*ble_advert_cb)(const uint8_t *ad, size_t len, int8_t rssi);

void ble_init(const uint8_t address[6]);
void ble_set_advert(const uint8_t *ad, size_t len, uint32_t interval_ms, uint64_t now_us);
void ble_set_scan(bool on);
/* runs due advertising events (blocking ~1.5 ms each) and delivers received adverts */
void ble_poll(uint64_t now_us, uint32_t (*random)(void), ble_advert_cb cb);

#endif
