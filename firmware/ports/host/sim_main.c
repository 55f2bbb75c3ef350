/* locar_sim: runs the in-process multi-node simulation from the command line.
 *
 *   locar_sim run [--nodes N] [--spacing M] [--seconds S] [--rate MS|auto] [--seed X] [--drift PPM] [--echo]
 *       N nodes on a grid (spacing M metres, all in one collision domain), prints per-neighbour rate,
 *       ranging success and distance error.
 *   locar_sim table [--seconds S] [--seed X] [--min-success F] [--check]
 *       derives the T_UWB lookup table: for each density the smallest T_UWB whose exchanges succeed at
 *       least F (default 0.9) of the time, and the per-neighbour rate it gives. Prints a C table.
 *       --check: exit 1 unless the result equals the table compiled into the firmware (tuwb_table.c). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "simnet.h"

typedef struct {
    double neighbor_rate_hz; /* mean over ordered pairs of reported ranges per second */
    double success;          /* ranges as initiator / polls */
    double mean_abs_err, max_abs_err;
    uint32_t polls, ranges, deferrals;
    double active_s, idle_s, energy_j; /* per node, averaged */
} run_result_t;

static void grid(int n, double spacing, sim_node_cfg_t *cfg, int64_t drift_ppb, uint64_t seed, uint16_t rate)
{
    int side = (int)ceil(sqrt((double)n));
    uint64_t r = seed;
    for (int i = 0; i < n; i++) {
        memset(&cfg[i], 0, sizeof cfg[i]);
        cfg[i].id = (uint16_t)(i + 1);
        cfg[i].pos[0] = spacing * (i % side);
        cfg[i].pos[1] = 1.0 + 0.1 * (i % 3);
        cfg[i].pos[2] = spacing * (i / side);
        r = r * 6364136223846793005ull + 1442695040888963407ull;
        cfg[i].drift_ppb = drift_ppb ? (int64_t)((r >> 33) % (uint64_t)(2 * drift_ppb + 1)) - drift_ppb : 0;
        cfg[i].bootmode = BOOTMODE_BLE_UWB;
        cfg[i].rate_ms = rate;
        cfg[i].boot_ps = (uint64_t)((r >> 20) % 50000u) * AIR_PS_PER_US; /* boots spread over 50 ms */
    }
}

static run_result_t run(int n, double spacing, double seconds, uint16_t rate, uint64_t seed, int64_t drift_ppb,
                        bool echo)
{
    sim_node_cfg_t cfg[SIM_MAX_NODES];
    grid(n, spacing, cfg, drift_ppb, seed, rate);
    air_params_t p = air_default_params();
    sim_t *s = sim_create(&p, cfg, n, seed);
    sim_set_echo(s, echo);
    const double warmup = 3.0; /* discovery first, then measure */
    sim_run_until(s, (uint64_t)(warmup * 1e12));
    sim_reset_pair_stats(s);
    uint32_t polls0 = 0, ranges0 = 0;
    for (int i = 0; i < n; i++) {
        polls0 += sim_node(s, i)->stats.polls;
        ranges0 += sim_node(s, i)->stats.ranges_initiator;
    }
    sim_run_until(s, (uint64_t)((warmup + seconds) * 1e12));
    run_result_t res = {0};
    double sum_rate = 0, sum_err = 0;
    uint32_t pairs = 0, count = 0;
    for (int a = 0; a < n; a++) {
        for (int b = 0; b < n; b++) {
            if (a == b) continue;
            const sim_pair_t *pr = sim_pair(s, a, b);
            sum_rate += pr->count / seconds;
            sum_err += pr->sum_abs_err;
            count += pr->count;
            if (pr->max_abs_err > res.max_abs_err) res.max_abs_err = pr->max_abs_err;
            pairs++;
        }
        res.polls += sim_node(s, a)->stats.polls;
        res.ranges += sim_node(s, a)->stats.ranges_initiator;
        res.deferrals += sim_node(s, a)->stats.deferrals;
    }
    for (int a = 0; a < n; a++) {
        const power_t *pw = &sim_node(s, a)->power;
        uint64_t now_us = sim_now_ps(s) / AIR_PS_PER_US;
        res.active_s += power_time_in_us(pw, PWR_ACTIVE, now_us) / 1e6 / n;
        res.idle_s += power_time_in_us(pw, PWR_IDLE, now_us) / 1e6 / n;
        res.energy_j += power_energy_mj(pw, now_us) / 1e3 / n;
    }
    res.polls -= polls0;
    res.ranges -= ranges0;
    res.neighbor_rate_hz = pairs ? sum_rate / pairs : 0;
    res.success = res.polls ? (double)res.ranges / res.polls : 0;
    res.mean_abs_err = count ? sum_err / count : 0;
    sim_destroy(s);
    return res;
}

static double arg_d(int argc, char **argv, const char *name, double def)
{
    for (int i = 2; i + 1 < argc; i++)
        if (strcmp(argv[i], name) == 0) return atof(argv[i + 1]);
    return def;
}

static bool flag(int argc, char **argv, const char *name)
{
    for (int i = 2; i < argc; i++)
        if (strcmp(argv[i], name) == 0) return true;
    return false;
}

int main(int argc, char **argv)
{
    if (argc < 2 || (strcmp(argv[1], "run") && strcmp(argv[1], "table"))) {
        fprintf(stderr, "usage: locar_sim run|table [options] (see the comment at the top of sim_main.c)\n");
        return 2;
    }
    uint64_t seed = (uint64_t)arg_d(argc, argv, "--seed", 1);
    double seconds = arg_d(argc, argv, "--seconds", 10);
    if (strcmp(argv[1], "run") == 0) {
        int n = (int)arg_d(argc, argv, "--nodes", 5);
        uint16_t rate = (uint16_t)arg_d(argc, argv, "--rate", 100);
        for (int i = 2; i + 1 < argc; i++)
            if (strcmp(argv[i], "--rate") == 0 && strcmp(argv[i + 1], "auto") == 0) rate = RATE_AUTO;
        if (n < 2 || n > SIM_MAX_NODES) {
            fprintf(stderr, "--nodes must be 2..%d\n", SIM_MAX_NODES);
            return 2;
        }
        run_result_t r = run(n, arg_d(argc, argv, "--spacing", 3.0), seconds, rate, seed,
                             (int64_t)(arg_d(argc, argv, "--drift", 10) * 1000), flag(argc, argv, "--echo"));
        char rate_text[16];
        if (rate == RATE_AUTO) snprintf(rate_text, sizeof rate_text, "auto");
        else snprintf(rate_text, sizeof rate_text, "%u", rate);
        printf("nodes=%d rate=%s per_neighbor_hz=%.3f success=%.3f polls=%u deferrals=%u mean_abs_err_m=%.4f "
               "max_abs_err_m=%.4f active_s=%.2f idle_s=%.2f energy_j=%.2f\n",
               n, rate_text, r.neighbor_rate_hz, r.success,
               r.polls, r.deferrals, r.mean_abs_err, r.max_abs_err, r.active_s, r.idle_s,
               r.energy_j);
        return 0;
    }
    double min_success = arg_d(argc, argv, "--min-success", 0.9);
    bool check = flag(argc, argv, "--check");
    int mismatches = 0;
    static const int densities[] = {2, 3, 4, 6, 8, 10, 12, 16, 20, 24, 32};
    static const uint16_t periods[] = {20, 25, 30, 40, 50, 60, 70, 80, 100, 120, 150, 200, 250, 300, 400, 500};
    printf("/* locar_sim table --seconds %g --seed %llu --min-success %g */\n", seconds, (unsigned long long)seed,
           min_success);
    printf("/* nodes  T_UWB_ms  success  per_neighbour_Hz */\n");
    for (size_t d = 0; d < sizeof densities / sizeof densities[0]; d++) {
        int n = densities[d];
        run_result_t best = {0};
        uint16_t best_t = periods[sizeof periods / sizeof periods[0] - 1];
        for (size_t k = 0; k < sizeof periods / sizeof periods[0]; k++) {
            run_result_t r = run(n, 3.0, seconds, periods[k], seed, 10000, false);
            if (!check) fprintf(stderr, "  n=%d T=%u success=%.3f rate=%.3f\n", n, periods[k], r.success, r.neighbor_rate_hz);
            if (r.success >= min_success) {
                best = r;
                best_t = periods[k];
                break;
            }
        }
        unsigned rate_mhz = (unsigned)lround(best.neighbor_rate_hz * 1000);
        printf("    {%d, %u, %u}, /* success %.3f */\n", n, best_t, rate_mhz, best.success);
        fflush(stdout);
        if (check) {
            const tuwb_entry_t *e = d < TUWB_TABLE_LEN ? &TUWB_TABLE[d] : NULL;
            if (!e || e->max_nodes != n || e->t_uwb_ms != best_t ||
                fabs((double)e->neighbor_rate_mhz - rate_mhz) > 0.02 * rate_mhz) {
                fprintf(stderr, "mismatch for %d nodes: firmware table has {%d, %u, %u}\n", n, e ? e->max_nodes : 0,
                        e ? e->t_uwb_ms : 0, e ? (unsigned)e->neighbor_rate_mhz : 0);
                mismatches++;
            }
        }
    }
    if (check && (mismatches || TUWB_TABLE_LEN != sizeof densities / sizeof densities[0])) {
        fprintf(stderr, "the compiled T_UWB table is not what the simulation gives: regenerate tuwb_table.c\n");
        return 1;
    }
    return 0;
}
