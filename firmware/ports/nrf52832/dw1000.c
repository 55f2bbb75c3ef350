#include "dw1000.h"

#include <string.h>

#include "board.h"
#include "nrf52.h"

/* register files */
#define DEV_ID 0x00
#define PANADR 0x03
#define SYS_CFG 0x04
#define SYS_TIME 0x06
#define TX_FCTRL 0x08
#define TX_BUFFER 0x09
#define DX_TIME 0x0A
#define SYS_CTRL 0x0D
#define SYS_STATUS 0x0F
#define RX_FINFO 0x10
#define RX_BUFFER 0x11
#define RX_TIME 0x15
#define TX_TIME 0x17
#define TX_ANTD 0x18
#define TX_POWER 0x1E
#define CHAN_CTRL 0x1F
#define AGC_CTRL 0x23
#define DRX_CONF 0x27
#define RF_CONF 0x28
#define TX_CAL 0x2A
#define FS_CTRL 0x2B
#define OTP_IF 0x2D
#define LDE_IF 0x2E
#define PMSC 0x36

/* SYS_CTRL bits */
#define SYS_CTRL_TXSTRT (1u << 1)
#define SYS_CTRL_TXDLYS (1u << 2)
#define SYS_CTRL_TRXOFF (1u << 6)
#define SYS_CTRL_WAIT4RESP (1u << 7)
#define SYS_CTRL_RXENAB (1u << 8)

/* SYS_STATUS bits */
#define ST_TXFRB (1u << 4)
#define ST_TXPRS (1u << 5)
#define ST_TXPHS (1u << 6)
#define ST_TXFRS (1u << 7)
#define ST_RXPRD (1u << 8)
#define ST_RXSFDD (1u << 9)
#define ST_LDEDONE (1u << 10)
#define ST_RXPHD (1u << 11)
#define ST_RXPHE (1u << 12)
#define ST_RXDFR (1u << 13)
#define ST_RXFCG (1u << 14)
#define ST_RXFCE (1u << 15)
#define ST_RXRFSL (1u << 16)
#define ST_RXRFTO (1u << 17)
#define ST_LDEERR (1u << 18)
#define ST_RXOVRR (1u << 20)
#define ST_RXPTO (1u << 21)
#define ST_RXSFDTO (1u << 26)
#define ST_HPDWARN (1u << 27)
#define ST_AFFREJ (1u << 29)
#define ST_TX_ALL (ST_TXFRB | ST_TXPRS | ST_TXPHS | ST_TXFRS)
#define ST_RX_GOOD (ST_RXDFR | ST_RXFCG | ST_RXPRD | ST_RXSFDD | ST_RXPHD | ST_LDEDONE)
#define ST_RX_ERR (ST_RXPHE | ST_RXFCE | ST_RXRFSL | ST_RXSFDTO | ST_AFFREJ | ST_LDEERR | ST_RXRFTO | ST_RXPTO | ST_RXOVRR)

/* TX_FCTRL: 6.8 Mbps (TXBR=2), ranging bit, 16 MHz PRF (TXPRF=1), preamble 128 (TXPSR=1, PE=1) */
#define TX_FCTRL_BASE ((2u << 13) | (1u << 15) | (1u << 16) | (1u << 18) | (1u << 20))

static bool rx_wanted;

static void dw_xfer(bool write, uint8_t reg, uint16_t sub, const uint8_t *wdata, uint8_t *rdata, size_t len)
{
    uint8_t hdr[3 + 127];
    size_t h = 0;
    hdr[h++] = (uint8_t)((write ? 0x80 : 0x00) | (sub ? 0x40 : 0x00) | (reg & 0x3F));
    if (sub) {
        if (sub < 0x80) {
            hdr[h++] = (uint8_t)sub;
        } else {
            hdr[h++] = (uint8_t)(0x80 | (sub & 0x7F));
            hdr[h++] = (uint8_t)(sub >> 7);
        }
    }
    if (write) {
        if (len > sizeof hdr - h) return;
        memcpy(hdr + h, wdata, len);
        spim_transfer(hdr, h + len, NULL, 0);
    } else {
        spim_transfer(hdr, h, rdata, len);
    }
}

static void dw_write(uint8_t reg, uint16_t sub, const void *data, size_t len) { dw_xfer(true, reg, sub, data, NULL, len); }
static void dw_read(uint8_t reg, uint16_t sub, void *data, size_t len) { dw_xfer(false, reg, sub, NULL, data, len); }

static void w8(uint8_t reg, uint16_t sub, uint8_t v) { dw_write(reg, sub, &v, 1); }
static void w16(uint8_t reg, uint16_t sub, uint16_t v)
{
    uint8_t b[2] = {(uint8_t)v, (uint8_t)(v >> 8)};
    dw_write(reg, sub, b, 2);
}
static void w32(uint8_t reg, uint16_t sub, uint32_t v)
{
    uint8_t b[4] = {(uint8_t)v, (uint8_t)(v >> 8), (uint8_t)(v >> 16), (uint8_t)(v >> 24)};
    dw_write(reg, sub, b, 4);
}
static uint32_t r32(uint8_t reg, uint16_t sub)
{
    uint8_t b[4];
    dw_read(reg, sub, b, 4);
    return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
}
static uint64_t r40(uint8_t reg, uint16_t sub)
{
    uint8_t b[5];
    dw_read(reg, sub, b, 5);
    uint64_t v = 0;
    for (int i = 4; i >= 0; i--) v = (v << 8) | b[i];
    return v;
}

uint32_t dw1000_read_device_id(void) { return r32(DEV_ID, 0); }

static void hard_reset(void)
{
    /* RSTn is open drain: drive low, then release (input) and let the chip pull it up */
    P0_PIN_CNF(PIN_DW_RST) = PIN_CNF_OUTPUT;
    P0_OUTCLR = 1u << PIN_DW_RST;
    delay_us(200);
    P0_PIN_CNF(PIN_DW_RST) = PIN_CNF_INPUT_CONNECT;
    delay_us(5000);
}

typedef struct {
    uint8_t channel;
    uint8_t pcode;         /* 16 MHz PRF preamble code */
    uint8_t rf_rxctrlh;
    uint32_t rf_txctrl;
    uint8_t tc_pgdelay;
    uint32_t fs_pllcfg;
    uint8_t fs_plltune;
    uint32_t tx_power;     /* smart TX power reference values, 16 MHz PRF */
} channel_cfg_t;

/* User Manual tables 38 (RF_TXCTRL), 35 (RF_RXCTRLH), 40 (TC_PGDELAY), 43/44 (FS_PLLCFG/TUNE),
 * 20 (TX_POWER) and 58 (preamble codes) */
static const channel_cfg_t CHANNELS[] = {
    {1, 1, 0xD8, 0x00005C40, 0xC9, 0x09000407, 0x1E, 0x15355575},
    {2, 3, 0xD8, 0x00045CA0, 0xC2, 0x08400508, 0x26, 0x15355575},
    {3, 5, 0xD8, 0x00086CC0, 0xC5, 0x08401009, 0x56, 0x0F2F4F6F},
    {4, 7, 0xBC, 0x00045C80, 0x95, 0x08400508, 0x26, 0x1F1F3F5F},
    {5, 3, 0xD8, 0x001E3FE0, 0xC0, 0x0800041D, 0xBE, 0x0E082848},
    {7, 7, 0xBC, 0x001E7DE0, 0x93, 0x0800041D, 0xBE, 0x32527292},
};

/* LDE_REPC per preamble code (6.8 Mbps: not divided by 8) */
static const uint16_t LDE_REPC[9] = {0, 0x5998, 0x5998, 0x51EA, 0x428E, 0x451E, 0x2E14, 0x8000, 0x51EA};

static void load_lde(void)
{
    /* User Manual 2.5.5.10: LDE microcode from ROM to RAM, clocks forced to XTI meanwhile */
    w16(PMSC, 0x00, 0x0301);
    w16(OTP_IF, 0x06, 0x8000);
    delay_us(150);
    w16(PMSC, 0x00, 0x0200);
}

bool dw1000_start(uint8_t channel, bool boosted_power, uint16_t panid, uint16_t short_addr)
{
    const channel_cfg_t *c = NULL;
    for (size_t i = 0; i < sizeof CHANNELS / sizeof CHANNELS[0]; i++)
        if (CHANNELS[i].channel == channel) c = &CHANNELS[i];
    if (!c) return false;
    spim_set_frequency(SPIM_FREQ_M2); /* <= 3 MHz until the PLL locks */
    hard_reset();
    if (dw1000_read_device_id() != DW1000_DEVICE_ID) return false;
    uint8_t clk = 0x01; /* SYSCLKS = XTI while configuring */
    dw_write(PMSC, 0x00, &clk, 1);
    load_lde();
    clk = 0x00; /* SYSCLKS = auto */
    dw_write(PMSC, 0x00, &clk, 1);
    spim_set_frequency(SPIM_FREQ_M8);

    w32(SYS_CFG, 0, 0x00001200u | (1u << 29)); /* defaults + RXAUTR; frame filtering off (we overhear) */
    uint32_t chan = c->channel | ((uint32_t)c->channel << 4) | (1u << 18) | ((uint32_t)c->pcode << 22) |
                    ((uint32_t)c->pcode << 27);
    w32(CHAN_CTRL, 0, chan);
    w32(TX_FCTRL, 0, TX_FCTRL_BASE);
    w16(AGC_CTRL, 0x04, 0x8870);     /* AGC_TUNE1, 16 MHz PRF */
    w32(AGC_CTRL, 0x0C, 0x2502A907); /* AGC_TUNE2 */
    w16(AGC_CTRL, 0x12, 0x0035);     /* AGC_TUNE3 */
    w16(DRX_CONF, 0x02, 0x0001);     /* DRX_TUNE0b: 6.8 Mbps, standard SFD */
    w16(DRX_CONF, 0x04, 0x0087);     /* DRX_TUNE1a: 16 MHz PRF */
    w16(DRX_CONF, 0x06, 0x0020);     /* DRX_TUNE1b: preamble 128..1024 at 6.8 Mbps */
    w32(DRX_CONF, 0x08, 0x311A002D); /* DRX_TUNE2: PAC 8, 16 MHz PRF */
    w16(DRX_CONF, 0x26, 0x0028);     /* DRX_TUNE4H: preamble >= 128 */
    w8(LDE_IF, 0x0806, 0x6D);        /* LDE_CFG1: NTM 13, PMULT 3 */
    w16(LDE_IF, 0x1806, 0x1607);     /* LDE_CFG2: 16 MHz PRF */
    w16(LDE_IF, 0x2804, LDE_REPC[c->pcode]);
    w8(RF_CONF, 0x0B, c->rf_rxctrlh);
    w32(RF_CONF, 0x0C, c->rf_txctrl);
    w8(TX_CAL, 0x0B, c->tc_pgdelay);
    w32(FS_CTRL, 0x07, c->fs_pllcfg);
    w8(FS_CTRL, 0x0B, c->fs_plltune);
    w8(FS_CTRL, 0x0E, 0x60 | 0x10); /* FS_XTALT: mid-range trim (no OTP calibration read) */
    w32(TX_POWER, 0, boosted_power ? 0x1F1F1F1Fu : c->tx_power);
    uint8_t pan[4] = {(uint8_t)short_addr, (uint8_t)(short_addr >> 8), (uint8_t)panid, (uint8_t)(panid >> 8)};
    dw_write(PANADR, 0, pan, 4);
    w16(TX_ANTD, 0, 0);        /* raw timestamps: the core applies the antenna delay */
    w16(LDE_IF, 0x1804, 0);    /* LDE_RXANTD */
    w32(SYS_STATUS, 0, 0xFFFFFFFFu);
    rx_wanted = false;
    return true;
}

void dw1000_stop(void)
{
    w32(SYS_CTRL, 0, SYS_CTRL_TRXOFF);
    rx_wanted = false;
    P0_PIN_CNF(PIN_DW_RST) = PIN_CNF_OUTPUT; /* held in reset: lowest power without the sleep sequence */
    P0_OUTCLR = 1u << PIN_DW_RST;
}

uint64_t dw1000_time(void) { return r40(SYS_TIME, 0); }

void dw1000_rx_enable(bool on)
{
    rx_wanted = on;
    w32(SYS_CTRL, 0, SYS_CTRL_TRXOFF);
    if (on) w32(SYS_CTRL, 0, SYS_CTRL_RXENAB);
}

bool dw1000_tx(const uint8_t *frame, size_t len, uint64_t at)
{
    if (len < 2 || len > 127) return false;
    w32(SYS_CTRL, 0, SYS_CTRL_TRXOFF);
    dw_write(TX_BUFFER, 0, frame, len - 2); /* the chip appends the FCS */
    w32(TX_FCTRL, 0, TX_FCTRL_BASE | (uint32_t)len);
    uint32_t ctrl = SYS_CTRL_TXSTRT | (rx_wanted ? SYS_CTRL_WAIT4RESP : 0);
    if (at) {
        uint8_t t[5];
        for (int i = 0; i < 5; i++) t[i] = (uint8_t)(at >> (8 * i));
        dw_write(DX_TIME, 0, t, 5);
        ctrl |= SYS_CTRL_TXDLYS;
    }
    w32(SYS_CTRL, 0, ctrl);
    if (at && (r32(SYS_STATUS, 0) & ST_HPDWARN)) { /* the time had already passed */
        w32(SYS_CTRL, 0, SYS_CTRL_TRXOFF);
        w32(SYS_STATUS, 0, ST_HPDWARN | ST_TX_ALL);
        if (rx_wanted) w32(SYS_CTRL, 0, SYS_CTRL_RXENAB);
        return false;
    }
    return true;
}

bool dw1000_poll(dw1000_event_t *ev)
{
    memset(ev, 0, sizeof *ev);
    uint32_t st = r32(SYS_STATUS, 0);
    if (st & ST_TXFRS) {
        ev->tx_done = true;
        ev->tx_time = r40(TX_TIME, 0);
        w32(SYS_STATUS, 0, ST_TX_ALL);
        return true;
    }
    if (st & ST_RXFCG) {
        uint32_t finfo = r32(RX_FINFO, 0);
        size_t len = finfo & 0x7F;
        if (len > DW1000_RX_MAX) len = DW1000_RX_MAX;
        dw_read(RX_BUFFER, 0, ev->frame, len);
        ev->len = len;
        ev->rx_time = r40(RX_TIME, 0);
        ev->rx_ok = true;
        w32(SYS_STATUS, 0, ST_RX_GOOD);
        if (rx_wanted) w32(SYS_CTRL, 0, SYS_CTRL_RXENAB);
        return true;
    }
    if (st & ST_RX_ERR) {
        w32(SYS_STATUS, 0, ST_RX_ERR | ST_RX_GOOD);
        w32(SYS_CTRL, 0, SYS_CTRL_TRXOFF);
        if (rx_wanted) w32(SYS_CTRL, 0, SYS_CTRL_RXENAB);
    }
    return false;
}
