/* locar_node: one LocAR node as one POSIX process, in real time.
 *
 *   locar_node --id N [--pos X,Y,Z] [--hub SOCKET] [--stdio] [--flash FILE] [--drift PPM] [--seed S]
 *              [--link PATH]
 *
 * The node's UART is a pseudo-terminal (default; its path is printed as "PTY <path>" on stdout, and
 * symlinked to --link PATH if given) or stdin/stdout (--stdio). Its radios talk to the air hub at
 * SOCKET (locar_air_hub); without --hub the radios are silent (a lone node: AT commands only).
 * --flash keeps the settings in a file across runs (else in memory). Exit with SIGINT/SIGTERM. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "air.h"
#include "hub_proto.h"
#include "locar/node.h"

typedef struct {
    locar_node_t node;
    locar_hal_t hal;
    int uart_in, uart_out, pty_slave;
    int hub;
    uint64_t boot_ns;
    uint64_t hub_epoch_ns;
    air_t clock; /* a one-node air: this node's DW1000 clock model, same formula as the hub's */
    uint64_t timer_deadline[TIMER_COUNT]; /* us since boot, 0 = stopped */
    uint64_t adv_deadline;
    uint8_t adv[32];
    size_t adv_len;
    uint32_t adv_interval_ms;
    uint8_t flash[2 * SETTINGS_SLOT_SIZE];
    const char *flash_path;
    uint64_t rng;
    bool uwb_on, reboot;
    uint32_t uart_dropped;
} proc_t;

static volatile sig_atomic_t stop_requested;
static void on_signal(int sig) { stop_requested = 1; }

static uint64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static uint64_t air_now_ps(proc_t *p) { return (mono_ns() - p->hub_epoch_ns) * 1000ull; }

static void hub_send(proc_t *p, hub_msg_t *m)
{
    if (p->hub < 0) return;
    if (send(p->hub, m, sizeof *m, MSG_NOSIGNAL) < 0 && errno != EAGAIN) {
        fprintf(stderr, "locar_node: air hub connection lost: %s\n", strerror(errno));
        close(p->hub);
        p->hub = -1;
    }
}

/* --------------------------------------------------------------- HAL */

static uint64_t h_now_us(void *ctx)
{
    proc_t *p = ctx;
    return (mono_ns() - p->boot_ns) / 1000u;
}
static void h_timer_start(void *ctx, locar_timer_t t, uint32_t delay_us)
{
    proc_t *p = ctx;
    p->timer_deadline[t] = h_now_us(p) + delay_us + 1;
}
static void h_timer_stop(void *ctx, locar_timer_t t) { ((proc_t *)ctx)->timer_deadline[t] = 0; }
static void h_uart(void *ctx, const uint8_t *d, size_t n)
{
    proc_t *p = ctx;
    while (n) {
        ssize_t w = write(p->uart_out, d, n);
        if (w <= 0) {
            if (w < 0 && errno == EINTR) continue;
            p->uart_dropped += (uint32_t)n; /* nobody reading the pty: drop rather than block the node */
            return;
        }
        d += w;
        n -= (size_t)w;
    }
}
static uint32_t h_uart_dropped(void *ctx) { return ((proc_t *)ctx)->uart_dropped; }
static bool h_flash_read(void *ctx, uint32_t off, void *buf, size_t len)
{
    proc_t *p = ctx;
    if (off + len > sizeof p->flash) return false;
    memcpy(buf, p->flash + off, len);
    return true;
}
static bool h_flash_write(void *ctx, uint32_t off, const void *buf, size_t len)
{
    proc_t *p = ctx;
    if (off + SETTINGS_SLOT_SIZE > sizeof p->flash || len > SETTINGS_SLOT_SIZE) return false;
    memset(p->flash + off, 0xFF, SETTINGS_SLOT_SIZE);
    memcpy(p->flash + off, buf, len);
    if (p->flash_path) {
        char tmp[4096];
        snprintf(tmp, sizeof tmp, "%s.tmp", p->flash_path);
        FILE *f = fopen(tmp, "wb");
        if (!f) return false;
        bool ok = fwrite(p->flash, 1, sizeof p->flash, f) == sizeof p->flash;
        ok = (fclose(f) == 0) && ok;
        if (!ok || rename(tmp, p->flash_path) != 0) return false; /* atomic replace, like an A/B page */
    }
    return true;
}
static void h_led(void *ctx, uint8_t led, bool on) {}
static uint32_t h_rng(void *ctx)
{
    proc_t *p = ctx;
    uint64_t z = (p->rng += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return (uint32_t)(z ^ (z >> 31));
}
static void h_reboot(void *ctx) { ((proc_t *)ctx)->reboot = true; }
static bool h_uwb_power(void *ctx, bool on, const uwb_config_t *c)
{
    proc_t *p = ctx;
    p->uwb_on = on;
    hub_msg_t m = {.type = HUB_UWB_POWER, .flag = on};
    hub_send(p, &m);
    return true;
}
static void h_uwb_rx(void *ctx, bool on)
{
    hub_msg_t m = {.type = HUB_UWB_RXON, .flag = on};
    hub_send(ctx, &m);
}
static uint64_t h_uwb_time(void *ctx)
{
    proc_t *p = ctx;
    return air_device_time(&p->clock, 0, air_now_ps(p));
}
static bool h_uwb_tx(void *ctx, const uint8_t *frame, size_t len, uint64_t at)
{
    proc_t *p = ctx;
    if (!p->uwb_on || len > sizeof ((hub_msg_t *)0)->data) return false;
    /* lateness is judged by the hub (with a grace for OS scheduling jitter); on the real chip a late
     * delayed TX fails here and the exchange times out the same way */
    hub_msg_t m = {.type = HUB_UWB_TX, .len = (uint8_t)len, .ts = at == UWB_TX_NOW ? AIR_NOW : at};
    memcpy(m.data, frame, len);
    hub_send(p, &m);
    return true;
}
static void h_ble_adv(void *ctx, const uint8_t *payload, size_t len, uint32_t interval_ms)
{
    proc_t *p = ctx;
    p->adv_len = len > sizeof p->adv ? sizeof p->adv : len;
    if (len) memcpy(p->adv, payload, p->adv_len);
    p->adv_interval_ms = interval_ms;
    p->adv_deadline = len ? h_now_us(p) + h_rng(p) % (interval_ms * 1000u) + 1 : 0;
}
static void h_ble_scan(void *ctx, bool on)
{
    hub_msg_t m = {.type = HUB_BLE_SCAN, .flag = on};
    hub_send(ctx, &m);
}

/* --------------------------------------------------------------- setup */

static int open_pty(proc_t *p, const char *link)
{
    int master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0) return -1;
    const char *name = ptsname(master);
    if (!name) return -1;
    /* keep a slave descriptor open ourselves: the master then never reads EIO when a client closes */
    p->pty_slave = open(name, O_RDWR | O_NOCTTY);
    if (p->pty_slave < 0) return -1;
    struct termios t;
    tcgetattr(p->pty_slave, &t);
    cfmakeraw(&t); /* bytes pass unchanged, like a USB CDC serial port */
    tcsetattr(p->pty_slave, TCSANOW, &t);
    fcntl(master, F_SETFL, O_NONBLOCK);
    if (link) {
        unlink(link);
        if (symlink(name, link) != 0) fprintf(stderr, "locar_node: cannot link %s: %s\n", link, strerror(errno));
    }
    printf("PTY %s\n", name);
    fflush(stdout);
    p->uart_in = p->uart_out = master;
    return 0;
}

static int connect_hub(proc_t *p, const char *path, uint16_t id, const double pos[3], int64_t drift_ppb)
{
    int fd = socket(AF_UNIX, SOCK_SEQPACKET, 0);
    struct sockaddr_un addr = {.sun_family = AF_UNIX};
    if (fd < 0 || strlen(path) >= sizeof addr.sun_path) return -1;
    strcpy(addr.sun_path, path);
    if (connect(fd, (struct sockaddr *)&addr, sizeof addr) != 0) {
        close(fd);
        return -1;
    }
    hub_msg_t m = {.type = HUB_HELLO, .id = id, .drift_ppb = drift_ppb, .clock_offset = p->clock.nodes[0].clock_offset};
    memcpy(m.pos, pos, sizeof m.pos);
    if (send(fd, &m, sizeof m, 0) != sizeof m || recv(fd, &m, sizeof m, 0) != sizeof m || m.type != HUB_WELCOME) {
        close(fd);
        return -1;
    }
    p->hub_epoch_ns = m.ts;
    p->hub = fd;
    return 0;
}

static void boot(proc_t *p, reset_reason_t reason, uint16_t id)
{
    p->boot_ns = mono_ns();
    memset(p->timer_deadline, 0, sizeof p->timer_deadline);
    p->adv_deadline = 0;
    p->uwb_on = false;
    p->uart_dropped = 0; /* "since boot", as every other AT+STATUS counter (a board's RAM starts over) */
    hub_msg_t off = {.type = HUB_UWB_POWER, .flag = 0};
    hub_send(p, &off);
    locar_node_init(&p->node, &p->hal, reason, id);
}

static double parse_pos(const char *s, double pos[3])
{
    return sscanf(s, "%lf,%lf,%lf", &pos[0], &pos[1], &pos[2]) == 3;
}

int main(int argc, char **argv)
{
    static proc_t p;
    long id = 1;
    double pos[3] = {0, 0, 0}, drift_ppm = 0;
    const char *hub_path = NULL, *link = NULL;
    bool use_stdio = false;
    uint64_t seed = 1;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--stdio")) use_stdio = true;
        else if (v && !strcmp(a, "--id")) id = atol(v), i++;
        else if (v && !strcmp(a, "--pos")) {
            if (!parse_pos(v, pos)) {
                fprintf(stderr, "locar_node: --pos expects X,Y,Z in metres, got '%s'\n", v);
                return 2;
            }
            i++;
        } else if (v && !strcmp(a, "--hub")) hub_path = v, i++;
        else if (v && !strcmp(a, "--flash")) p.flash_path = v, i++;
        else if (v && !strcmp(a, "--drift")) drift_ppm = atof(v), i++;
        else if (v && !strcmp(a, "--seed")) seed = strtoull(v, NULL, 0), i++;
        else if (v && !strcmp(a, "--link")) link = v, i++;
        else {
            fprintf(stderr, "usage: locar_node --id N [--pos X,Y,Z] [--hub SOCKET] [--stdio] [--flash FILE] "
                            "[--drift PPM] [--seed S] [--link PATH]\n");
            return 2;
        }
    }
    if (id < 1 || id > 0xFFFE) {
        fprintf(stderr, "locar_node: --id must be 1..65534\n");
        return 2;
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);
    p.rng = seed * 0x9E3779B97F4A7C15ull + (uint64_t)id;
    p.hub = -1;
    memset(p.flash, 0xFF, sizeof p.flash);
    if (p.flash_path) {
        FILE *f = fopen(p.flash_path, "rb");
        if (f) {
            size_t got = fread(p.flash, 1, sizeof p.flash, f);
            (void)got; /* a short file keeps the erased tail: reads as corrupt or empty, as a real chip would */
            fclose(f);
        }
    }
    air_params_t ap = air_default_params();
    air_init(&p.clock, &ap, seed);
    air_add_node(&p.clock, (uint16_t)id, pos, (int64_t)(drift_ppm * 1000), ((uint64_t)h_rng(&p) << 8));
    p.hub_epoch_ns = mono_ns();
    if (hub_path && connect_hub(&p, hub_path, (uint16_t)id, pos, (int64_t)(drift_ppm * 1000)) != 0) {
        fprintf(stderr, "locar_node: cannot reach the air hub at %s: %s\n", hub_path, strerror(errno));
        return 1;
    }
    if (use_stdio) {
        p.uart_in = STDIN_FILENO;
        p.uart_out = STDOUT_FILENO;
    } else if (open_pty(&p, link) != 0) {
        fprintf(stderr, "locar_node: cannot open a pseudo-terminal: %s\n", strerror(errno));
        return 1;
    }
    p.hal = (locar_hal_t){.ctx = &p,
                          .now_us = h_now_us,
                          .timer_start = h_timer_start,
                          .timer_stop = h_timer_stop,
                          .uart_write = h_uart,
                          .uart_dropped = h_uart_dropped,
                          .flash_read = h_flash_read,
                          .flash_erase_write = h_flash_write,
                          .led_set = h_led,
                          .rng = h_rng,
                          .reboot = h_reboot,
                          .uwb_power = h_uwb_power,
                          .uwb_rx_enable = h_uwb_rx,
                          .uwb_time = h_uwb_time,
                          .uwb_tx = h_uwb_tx,
                          .ble_advertise = h_ble_adv,
                          .ble_scan = h_ble_scan,
                          /* socket hops and a shared CPU add milliseconds the real radio never sees */
                          .twr_step_timeout_us = 30000};
    boot(&p, RESET_POWER_ON, (uint16_t)id);

    while (!stop_requested) {
        uint64_t now = h_now_us(&p), next = now + 100000;
        for (int t = 0; t < TIMER_COUNT; t++)
            if (p.timer_deadline[t] && p.timer_deadline[t] < next) next = p.timer_deadline[t];
        if (p.adv_deadline && p.adv_deadline < next) next = p.adv_deadline;
        struct pollfd fds[2] = {{.fd = p.uart_in, .events = POLLIN}, {.fd = p.hub, .events = POLLIN}};
        int timeout_ms = next > now ? (int)((next - now + 999) / 1000) : 0;
        int r = poll(fds, p.hub >= 0 ? 2 : 1, timeout_ms);
        if (r < 0 && errno != EINTR) break;
        if (r > 0 && (fds[0].revents & (POLLIN | POLLHUP))) { /* a pipe at EOF only says POLLHUP */
            uint8_t buf[256];
            ssize_t n = read(p.uart_in, buf, sizeof buf);
            if (n > 0) locar_node_on_uart_rx(&p.node, buf, (size_t)n);
            else if (n == 0 && use_stdio) break; /* stdin closed */
        }
        if (r > 0 && p.hub >= 0 && (fds[1].revents & (POLLIN | POLLHUP | POLLERR))) {
            hub_msg_t m;
            ssize_t n = recv(p.hub, &m, sizeof m, MSG_DONTWAIT);
            if (n == 0 || (n < 0 && errno != EAGAIN)) {
                fprintf(stderr, "locar_node: air hub closed the connection\n");
                close(p.hub);
                p.hub = -1;
            } else if (n == sizeof m && m.len <= sizeof m.data) {
                if (m.type == HUB_UWB_RX && p.uwb_on) locar_node_on_uwb_rx(&p.node, m.data, m.len, m.ts);
                else if (m.type == HUB_UWB_TXDONE && p.uwb_on) locar_node_on_uwb_tx_done(&p.node, m.ts);
                else if (m.type == HUB_BLE_RX) locar_node_on_ble_advert(&p.node, m.data, m.len, m.rssi);
            }
        }
        now = h_now_us(&p);
        for (int t = 0; t < TIMER_COUNT; t++) {
            if (p.timer_deadline[t] && p.timer_deadline[t] <= now) {
                p.timer_deadline[t] = 0;
                locar_node_on_timer(&p.node, (locar_timer_t)t);
            }
        }
        if (p.adv_deadline && p.adv_deadline <= now) {
            hub_msg_t m = {.type = HUB_BLE_ADV, .len = (uint8_t)p.adv_len};
            memcpy(m.data, p.adv, p.adv_len);
            hub_send(&p, &m);
            p.adv_deadline = now + p.adv_interval_ms * 1000u + h_rng(&p) % 10000u;
        }
        if (p.reboot) {
            p.reboot = false;
            boot(&p, RESET_SOFTWARE, (uint16_t)id);
        }
    }
    if (link) unlink(link);
    return 0;
}
