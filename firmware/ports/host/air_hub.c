/* locar_air_hub: the shared simulated air for node processes, in real time.
 *
 *   locar_air_hub --socket PATH [--seed S] [--uwb-drop P] [--ble-drop P] [--noise M] [--grace-ms MS]
 *
 * Listens on a Unix SOCK_SEQPACKET socket; every locar_node --hub PATH connects and says hello with its
 * id, position and clock. The hub delivers UWB frames with time-of-flight timestamps from the air model
 * (air.c, the same one the in-process simulator uses) and BLE advertisements to scanning nodes in range.
 * Air time 0 = the hub's start (CLOCK_MONOTONIC), shared with the nodes in the welcome message.
 * Prints "HUB <path>" when ready. HUB_MOVE messages (see hub_proto.h) move a node. */
#define _GNU_SOURCE
#include <errno.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include "air.h"
#include "hub_proto.h"

#define MAX_CLIENTS 64
#define MAX_PENDING 8192

typedef struct {
    uint64_t t_ps;
    int node;
    bool txdone;
    air_delivery_t d;
    hub_msg_t msg;
} pending_t;

static air_t air;
static int client_fd[MAX_CLIENTS];
static int client_node[MAX_CLIENTS]; /* air index or -1 */
static int node_client[AIR_MAX_NODES];
static pending_t pending[MAX_PENDING];
static int npending;
static uint64_t epoch_ns;
static volatile sig_atomic_t stop_requested;
static uint32_t dropped_pending, late_tx;

static void on_signal(int sig) { stop_requested = 1; }

static uint64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}
static uint64_t now_ps(void) { return (mono_ns() - epoch_ns) * 1000ull; }

static void send_to_node(int node, hub_msg_t *m)
{
    int c = node_client[node];
    if (c >= 0 && client_fd[c] >= 0) send(client_fd[c], m, sizeof *m, MSG_NOSIGNAL | MSG_DONTWAIT);
}

static void queue(const pending_t *p)
{
    if (npending >= MAX_PENDING) {
        dropped_pending++;
        return;
    }
    pending[npending++] = *p;
}

static int find_node(uint16_t id)
{
    for (int i = 0; i < air.count; i++)
        if (air.nodes[i].id == id) return i;
    return -1;
}

static void handle(int c, hub_msg_t *m)
{
    int node = client_node[c];
    if (m->type == HUB_HELLO) {
        int idx = find_node(m->id);
        if (idx < 0) idx = air_add_node(&air, m->id, m->pos, m->drift_ppb, m->clock_offset);
        if (idx < 0) return;
        air_node_t *n = &air.nodes[idx];
        memcpy(n->pos, m->pos, sizeof n->pos);
        n->drift_ppb = m->drift_ppb;
        n->clock_offset = m->clock_offset & 0xFFFFFFFFFFull;
        n->uwb_on = n->rx_on = n->scanning = false;
        client_node[c] = idx;
        node_client[idx] = c;
        hub_msg_t w = {.type = HUB_WELCOME, .id = m->id, .ts = epoch_ns};
        send(client_fd[c], &w, sizeof w, MSG_NOSIGNAL);
        fprintf(stderr, "air hub: node %u joined at (%.2f, %.2f, %.2f)\n", m->id, m->pos[0], m->pos[1], m->pos[2]);
        return;
    }
    if (m->type == HUB_MOVE) {
        int idx = find_node(m->id);
        if (idx >= 0) memcpy(air.nodes[idx].pos, m->pos, sizeof m->pos);
        return;
    }
    if (node < 0 || m->len > sizeof m->data) return;
    air_node_t *n = &air.nodes[node];
    switch (m->type) {
    case HUB_UWB_POWER:
        n->uwb_on = m->flag;
        if (!m->flag) n->rx_on = false;
        break;
    case HUB_UWB_RXON: n->rx_on = m->flag; break;
    case HUB_BLE_SCAN: n->scanning = m->flag; break;
    case HUB_UWB_TX: {
        if (!n->uwb_on) break;
        air_delivery_t d[AIR_MAX_NODES];
        uint64_t raw, done;
        int k = air_uwb_transmit(&air, node, m->len, m->ts, now_ps(), &raw, &done, d, AIR_MAX_NODES);
        if (k < 0) {
            late_tx++;
            break;
        }
        pending_t td = {.t_ps = done, .node = node, .txdone = true, .msg = {.type = HUB_UWB_TXDONE, .ts = raw}};
        queue(&td);
        for (int i = 0; i < k; i++) {
            pending_t rx = {.t_ps = d[i].deliver_ps, .node = d[i].node, .d = d[i],
                            .msg = {.type = HUB_UWB_RX, .len = m->len, .ts = d[i].raw_rx}};
            memcpy(rx.msg.data, m->data, m->len);
            queue(&rx);
        }
        break;
    }
    case HUB_BLE_ADV: {
        int rx[AIR_MAX_NODES];
        int8_t rssi[AIR_MAX_NODES];
        int k = air_ble_receivers(&air, node, rx, rssi, AIR_MAX_NODES);
        for (int i = 0; i < k; i++) {
            hub_msg_t out = {.type = HUB_BLE_RX, .len = m->len, .rssi = rssi[i], .id = n->id};
            memcpy(out.data, m->data, m->len);
            send_to_node(rx[i], &out);
        }
        break;
    }
    default: break;
    }
}

static void deliver_due(void)
{
    uint64_t now = now_ps();
    /* deliver in time order: collisions were decided when the frames were sent */
    for (;;) {
        int best = -1;
        for (int i = 0; i < npending; i++)
            if (pending[i].t_ps <= now && (best < 0 || pending[i].t_ps < pending[best].t_ps)) best = i;
        if (best < 0) return;
        pending_t p = pending[best];
        pending[best] = pending[--npending];
        if (p.txdone || air_delivery_ok(&air, &p.d)) send_to_node(p.node, &p.msg);
    }
}

int main(int argc, char **argv)
{
    const char *path = NULL;
    air_params_t params = air_default_params();
    params.late_grace_ps = 50ull * 1000000000ull; /* 50 ms */
    uint64_t seed = 1;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--socket")) path = argv[i + 1];
        else if (!strcmp(argv[i], "--seed")) seed = strtoull(argv[i + 1], NULL, 0);
        else if (!strcmp(argv[i], "--uwb-drop")) params.uwb_drop = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--ble-drop")) params.ble_drop = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--noise")) params.range_noise_m = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--grace-ms")) params.late_grace_ps = (uint64_t)(atof(argv[i + 1]) * 1e9);
        else path = NULL, i = argc;
    }
    if (!path) {
        fprintf(stderr, "usage: locar_air_hub --socket PATH [--seed S] [--uwb-drop P] [--ble-drop P] [--noise M] "
                        "[--grace-ms MS]\n");
        return 2;
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);
    air_init(&air, &params, seed);
    for (int i = 0; i < MAX_CLIENTS; i++) client_fd[i] = -1, client_node[i] = -1;
    for (int i = 0; i < AIR_MAX_NODES; i++) node_client[i] = -1;
    int lfd = socket(AF_UNIX, SOCK_SEQPACKET, 0);
    struct sockaddr_un addr = {.sun_family = AF_UNIX};
    if (lfd < 0 || strlen(path) >= sizeof addr.sun_path) {
        fprintf(stderr, "locar_air_hub: bad socket path %s\n", path);
        return 1;
    }
    strcpy(addr.sun_path, path);
    unlink(path);
    if (bind(lfd, (struct sockaddr *)&addr, sizeof addr) != 0 || listen(lfd, 16) != 0) {
        fprintf(stderr, "locar_air_hub: cannot listen on %s: %s\n", path, strerror(errno));
        return 1;
    }
    epoch_ns = mono_ns();
    printf("HUB %s\n", path);
    fflush(stdout);
    while (!stop_requested) {
        struct pollfd fds[MAX_CLIENTS + 1];
        int map[MAX_CLIENTS + 1], nf = 0;
        fds[nf] = (struct pollfd){.fd = lfd, .events = POLLIN};
        map[nf++] = -1;
        for (int c = 0; c < MAX_CLIENTS; c++)
            if (client_fd[c] >= 0) {
                fds[nf] = (struct pollfd){.fd = client_fd[c], .events = POLLIN};
                map[nf++] = c;
            }
        uint64_t wait_ns = 50000000ull;
        if (npending) {
            uint64_t now = now_ps(), next = UINT64_MAX;
            for (int i = 0; i < npending; i++)
                if (pending[i].t_ps < next) next = pending[i].t_ps;
            wait_ns = next <= now ? 0 : (next - now) / 1000u;
        }
        struct timespec timeout = {.tv_sec = (time_t)(wait_ns / 1000000000ull), .tv_nsec = (long)(wait_ns % 1000000000ull)};
        int r = ppoll(fds, (nfds_t)nf, &timeout, NULL);
        if (r < 0 && errno != EINTR) break;
        for (int i = 0; r > 0 && i < nf; i++) {
            if (!(fds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
            if (map[i] < 0) {
                int fd = accept(lfd, NULL, NULL);
                int c = 0;
                while (c < MAX_CLIENTS && client_fd[c] >= 0) c++;
                if (fd >= 0 && c < MAX_CLIENTS) client_fd[c] = fd, client_node[c] = -1;
                else if (fd >= 0) close(fd);
                continue;
            }
            int c = map[i];
            hub_msg_t m;
            ssize_t n = recv(client_fd[c], &m, sizeof m, MSG_DONTWAIT);
            if (n == sizeof m) {
                handle(c, &m);
            } else if (n == 0 || (n < 0 && errno != EAGAIN)) {
                int node = client_node[c];
                if (node >= 0) {
                    air.nodes[node].uwb_on = air.nodes[node].rx_on = air.nodes[node].scanning = false;
                    node_client[node] = -1;
                }
                close(client_fd[c]);
                client_fd[c] = -1;
                client_node[c] = -1;
            }
        }
        deliver_due();
    }
    unlink(path);
    fprintf(stderr, "air hub: stopped (late delayed TX %u, queue overflow %u)\n", late_tx, dropped_pending);
    return 0;
}
