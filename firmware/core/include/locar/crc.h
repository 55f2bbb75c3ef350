/* CRCs used by the firmware: CRC-16/CCITT-FALSE for host frames, CRC-16/KERMIT for the IEEE 802.15.4
 * FCS (what the DW1000 appends), CRC-32/ISO-HDLC for the settings record. */
#ifndef LOCAR_CRC_H
#define LOCAR_CRC_H
#include <stddef.h>
#include <stdint.h>

/* poly 0x1021, init 0xFFFF, no reflection, no xorout; check("123456789") = 0x29B1 */
uint16_t crc16_ccitt(const void *data, size_t len);
/* poly 0x1021 reflected, init 0x0000; check("123456789") = 0x2189 (802.15.4 FCS, sent LE) */
uint16_t crc16_kermit(const void *data, size_t len);
/* poly 0x04C11DB7 reflected, init/xorout 0xFFFFFFFF; check("123456789") = 0xCBF43926 */
uint32_t crc32_ieee(const void *data, size_t len);

#endif
