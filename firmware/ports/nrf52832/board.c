#include "board.h"

#include <string.h>

#include "locar/hal.h"
#include "locar/settings.h"
#include "nrf52.h"

extern uint32_t __settings_start;

static volatile uint32_t rtc_overflows;
static uint8_t reset_reason;

void RTC1_IRQHandler(void)
{
    if (RTC1_EVENTS_OVRFLW) {
        RTC1_EVENTS_OVRFLW = 0;
        rtc_overflows++;
    }
}

static void nvic_enable(int irq) { NVIC_ISER0 = 1u << irq; }

void board_init(void)
{
    uint32_t r = POWER_RESETREAS;
    POWER_RESETREAS = r; /* clear for the next boot */
    if (r & RESETREAS_LOCKUP) reset_reason = RESET_LOCKUP;
    else if (r & RESETREAS_DOG) reset_reason = RESET_WATCHDOG;
    else if (r & RESETREAS_SREQ) reset_reason = RESET_SOFTWARE;
    else if (r & RESETREAS_RESETPIN) reset_reason = RESET_PIN;
    else if (r == 0) reset_reason = RESET_POWER_ON;
    else reset_reason = RESET_OTHER;

    /* HF crystal for the RADIO, LF crystal for the RTC */
    CLOCK_EVENTS_HFCLKSTARTED = 0;
    CLOCK_TASKS_HFCLKSTART = 1;
    while (!CLOCK_EVENTS_HFCLKSTARTED) {
    }
    CLOCK_LFCLKSRC = 1; /* Xtal */
    CLOCK_EVENTS_LFCLKSTARTED = 0;
    CLOCK_TASKS_LFCLKSTART = 1;
    while (!CLOCK_EVENTS_LFCLKSTARTED) {
    }
    RTC1_PRESCALER = 0; /* 32768 Hz: 30.5 us resolution, 24-bit counter overflows every 512 s */
    RTC1_EVTENSET = RTC_INT_OVRFLW;
    RTC1_INTENSET = RTC_INT_OVRFLW;
    nvic_enable(IRQ_RTC1);
    RTC1_TASKS_START = 1;

    const uint8_t leds[] = {PIN_LED_GREEN, PIN_LED_RED, PIN_LED_RED2, PIN_LED_BLUE};
    for (size_t i = 0; i < sizeof leds; i++) {
        P0_PIN_CNF(leds[i]) = PIN_CNF_OUTPUT;
        P0_OUTSET = 1u << leds[i]; /* off (active low) */
    }
    RNG_CONFIG = 1; /* bias correction */
}

uint64_t board_now_us(void)
{
    uint32_t ovf, cnt;
    do { /* consistent pair across an overflow */
        ovf = rtc_overflows;
        cnt = RTC1_COUNTER;
    } while (ovf != rtc_overflows || RTC1_EVENTS_OVRFLW);
    uint64_t ticks = ((uint64_t)ovf << 24) | cnt;
    return ticks * 1000000u / 32768u;
}

void board_led(uint8_t led, bool on)
{
    static const uint8_t pins[] = {PIN_LED_GREEN, PIN_LED_BLUE, PIN_LED_RED, PIN_LED_RED2};
    if (led >= sizeof pins) return;
    if (on) P0_OUTCLR = 1u << pins[led];
    else P0_OUTSET = 1u << pins[led];
}

uint32_t board_random(void)
{
    uint32_t v = 0;
    RNG_TASKS_START = 1;
    for (int i = 0; i < 4; i++) {
        RNG_EVENTS_VALRDY = 0;
        while (!RNG_EVENTS_VALRDY) {
        }
        v = (v << 8) | (RNG_VALUE & 0xFF);
    }
    return v;
}

uint8_t board_reset_reason(void) { return reset_reason; }

void board_reboot(void)
{
    __asm volatile("dsb");
    SCB_AIRCR = AIRCR_SYSRESETREQ;
    for (;;) {
    }
}

uint16_t board_device_id16(void)
{
    uint16_t id = (uint16_t)(FICR_DEVICEID0 ^ (FICR_DEVICEID0 >> 16) ^ FICR_DEVICEID1);
    return (id == 0 || id == 0xFFFF) ? 1 : id;
}

void board_device_address(uint8_t addr[6])
{
    uint32_t a0 = FICR_DEVICEADDR0, a1 = FICR_DEVICEADDR1;
    for (int i = 0; i < 4; i++) addr[i] = (uint8_t)(a0 >> (8 * i));
    addr[4] = (uint8_t)a1;
    addr[5] = (uint8_t)((a1 >> 8) | 0xC0); /* random static: two top bits set */
}

void delay_us(uint32_t us)
{
    uint64_t end = board_now_us() + us + 31;
    while (board_now_us() < end) {
    }
}

void watchdog_start(uint32_t timeout_ms)
{
    WDT_CONFIG = 1; /* keep running while the CPU sleeps, pause while halted by a debugger */
    WDT_CRV = timeout_ms * 32768u / 1000u;
    WDT_RREN = 1;   /* reload register 0 */
    WDT_TASKS_START = 1;
}

void watchdog_feed(void) { WDT_RR0 = WDT_RELOAD; }

/* ------------------------------------------------------------------ UARTE0 */

#define UART_RX_RING 256
static volatile uint8_t rx_ring[UART_RX_RING];
static volatile uint16_t rx_head, rx_tail;
static volatile uint32_t rx_dropped; /* written by the interrupt only; an aligned word reads atomically */
static uint8_t rx_dma[2];
static uint8_t rx_dma_next;
static uint8_t tx_ring[UART_TX_RING];
static uint16_t tx_head, tx_tail;
static uint8_t tx_dma[UART_TX_CHUNK];
static bool tx_busy;

void UARTE0_UART0_IRQHandler(void)
{
    /* ENDRX first: it belongs to the buffer latched before the RXSTARTED that may also be pending */
    if (UARTE0_EVENTS_ENDRX) {
        UARTE0_EVENTS_ENDRX = 0;
        uint16_t next = (uint16_t)((rx_head + 1) % UART_RX_RING);
        if (next != rx_tail) {
            rx_ring[rx_head] = rx_dma[rx_dma_next ^ 1];
            rx_head = next;
        } else {
            rx_dropped++; /* full ring: the byte is lost (AT+COUNTERS uart_rx_dropped); its line arrives mangled */
        }
    }
    if (UARTE0_EVENTS_RXSTARTED) {
        /* the DMA latched the current buffer: point at the other one for the next byte */
        UARTE0_EVENTS_RXSTARTED = 0;
        rx_dma_next ^= 1;
        UARTE0_RXD_PTR = (uint32_t)(uintptr_t)&rx_dma[rx_dma_next];
    }
}

_Static_assert(UART_BAUD == 115200u, "uart_init sets UARTE_BAUD_115200: change both together");

void uart_init(void)
{
    P0_PIN_CNF(PIN_UART_TX) = PIN_CNF_OUTPUT;
    P0_OUTSET = 1u << PIN_UART_TX;
    P0_PIN_CNF(PIN_UART_RX) = PIN_CNF_INPUT_CONNECT;
    UARTE0_PSEL_TXD = PIN_UART_TX;
    UARTE0_PSEL_RXD = PIN_UART_RX;
    UARTE0_PSEL_RTS = PSEL_DISCONNECTED;
    UARTE0_PSEL_CTS = PSEL_DISCONNECTED;
    UARTE0_BAUDRATE = UARTE_BAUD_115200;
    UARTE0_CONFIG = 0; /* 8N1, no flow control */
    UARTE0_ENABLE = UARTE_ENABLE_ENABLED;
    rx_dma_next = 0;
    UARTE0_RXD_PTR = (uint32_t)(uintptr_t)&rx_dma[0];
    UARTE0_RXD_MAXCNT = 1;
    REG(UARTE0_BASE + 0x200) = 1u << 5; /* SHORTS: ENDRX_STARTRX */
    UARTE0_INTENSET = UARTE_INT_ENDRX | UARTE_INT_RXSTARTED;
    nvic_enable(IRQ_UARTE0);
    UARTE0_TASKS_STARTRX = 1;
}

size_t uart_read(uint8_t *buf, size_t cap)
{
    size_t n = 0;
    while (n < cap && rx_tail != rx_head) {
        buf[n++] = rx_ring[rx_tail];
        rx_tail = (uint16_t)((rx_tail + 1) % UART_RX_RING);
    }
    return n;
}

uint32_t uart_rx_dropped(void) { return rx_dropped; }

size_t uart_write(const uint8_t *data, size_t len)
{
    size_t n = 0;
    while (n < len) {
        uint16_t next = (uint16_t)((tx_head + 1) % UART_TX_RING);
        if (next == tx_tail) break; /* full: the caller waits for room or drops the rest */
        tx_ring[tx_head] = data[n++];
        tx_head = next;
    }
    uart_poll();
    return n;
}

void uart_poll(void)
{
    if (tx_busy) {
        if (!UARTE0_EVENTS_ENDTX) return;
        UARTE0_EVENTS_ENDTX = 0;
        tx_busy = false;
    }
    size_t n = 0;
    while (n < sizeof tx_dma && tx_tail != tx_head) {
        tx_dma[n++] = tx_ring[tx_tail];
        tx_tail = (uint16_t)((tx_tail + 1) % UART_TX_RING);
    }
    if (!n) return;
    UARTE0_TXD_PTR = (uint32_t)(uintptr_t)tx_dma; /* EasyDMA reads RAM only: copy out of the ring */
    UARTE0_TXD_MAXCNT = n;
    UARTE0_EVENTS_ENDTX = 0;
    UARTE0_TASKS_STARTTX = 1;
    tx_busy = true;
}

/* ------------------------------------------------------------------ SPIM1 */

static uint8_t spi_tx[160], spi_rx[160];

void spim_init(uint32_t frequency)
{
    P0_PIN_CNF(PIN_DW_SPI_CS) = PIN_CNF_OUTPUT;
    P0_OUTSET = 1u << PIN_DW_SPI_CS;
    P0_PIN_CNF(PIN_DW_SPI_CLK) = PIN_CNF_OUTPUT;
    P0_PIN_CNF(PIN_DW_SPI_MOSI) = PIN_CNF_OUTPUT;
    P0_PIN_CNF(PIN_DW_SPI_MISO) = PIN_CNF_INPUT_CONNECT;
    SPIM1_PSEL_SCK = PIN_DW_SPI_CLK;
    SPIM1_PSEL_MOSI = PIN_DW_SPI_MOSI;
    SPIM1_PSEL_MISO = PIN_DW_SPI_MISO;
    SPIM1_CONFIG = 0; /* MSB first, CPOL 0, CPHA 0 (DW1000 SPI mode 0) */
    SPIM1_ORC = 0xFF;
    SPIM1_FREQUENCY = frequency;
    SPIM1_ENABLE = SPIM_ENABLE_ENABLED;
}

void spim_set_frequency(uint32_t frequency) { SPIM1_FREQUENCY = frequency; }

/* tx_len header/data bytes out, then rx_len bytes in (clocked with 0xFF), in one CS assertion */
void spim_transfer(const uint8_t *tx, size_t tx_len, uint8_t *rx, size_t rx_len)
{
    size_t total = tx_len + rx_len;
    if (total > sizeof spi_tx) return;
    memcpy(spi_tx, tx, tx_len);
    memset(spi_tx + tx_len, 0xFF, rx_len);
    P0_OUTCLR = 1u << PIN_DW_SPI_CS;
    SPIM1_TXD_PTR = (uint32_t)(uintptr_t)spi_tx;
    SPIM1_TXD_MAXCNT = total;
    SPIM1_RXD_PTR = (uint32_t)(uintptr_t)spi_rx;
    SPIM1_RXD_MAXCNT = total;
    SPIM1_EVENTS_END = 0;
    SPIM1_TASKS_START = 1;
    while (!SPIM1_EVENTS_END) {
    }
    P0_OUTSET = 1u << PIN_DW_SPI_CS;
    if (rx_len) memcpy(rx, spi_rx + tx_len, rx_len);
}

/* ------------------------------------------------------------------ NVMC */

static uint32_t settings_base(void) { return (uint32_t)(uintptr_t)&__settings_start; }

bool flash_read(uint32_t offset, void *buf, size_t len)
{
    if (offset + len > 2u * SETTINGS_SLOT_SIZE) return false;
    memcpy(buf, (const void *)(uintptr_t)(settings_base() + offset), len);
    return true;
}

bool flash_erase_write(uint32_t offset, const void *buf, size_t len)
{
    if (offset % SETTINGS_SLOT_SIZE || len > SETTINGS_SLOT_SIZE) return false;
    uint32_t addr = settings_base() + offset;
    NVMC_CONFIG = NVMC_CONFIG_EEN;
    while (!NVMC_READY) {
    }
    NVMC_ERASEPAGE = addr;
    while (!NVMC_READY) {
    }
    NVMC_CONFIG = NVMC_CONFIG_WEN;
    const uint8_t *p = buf;
    for (size_t i = 0; i < len; i += 4) {
        uint32_t word = 0xFFFFFFFFu;
        size_t k = len - i < 4 ? len - i : 4;
        memcpy(&word, p + i, k);
        REG(addr + i) = word;
        while (!NVMC_READY) {
        }
    }
    NVMC_CONFIG = NVMC_CONFIG_REN;
    return memcmp((const void *)(uintptr_t)addr, buf, len) == 0;
}
