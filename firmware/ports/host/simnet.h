/* In-process discrete-event simulation of several LocAR nodes sharing one air. Simulated time runs
 * as fast as the CPU allows and is fully deterministic for a seed. Each node is a complete
 * locar_node_t with its own HAL instance (clock, timers, UART capture, flash, radios). */
#ifndef LOCAR_SIMNET_H
#define LOCAR_SIMNET_H
#include <stdbool.h>
#include <stdint.h>

#include "air.h"
#include "locar/node.h"

#define SIM_MAX_NODES AIR_MAX_NODES

typedef struct {
    uint16_t id;
    double pos[3];
    int64_t drift_ppb;
    uint8_t bootmode;   /* applied to fresh flash before boot */
    uint16_t rate_ms;   /* AT+RATE value applied before boot (RATE_AUTO allowed) */
    uint64_t boot_ps;   /* when the node powers on */
} sim_node_cfg_t;

/* Per ordered pair statistics gathered from the nodes' +RANGE reports. */
typedef struct {
    uint32_t count;
    double sum_err, sum_abs_err, max_abs_err;
    uint64_t first_ps;
} sim_pair_t;

typedef struct sim sim_t;

sim_t *sim_create(const air_params_t *params, const sim_node_cfg_t *nodes, int count, uint64_t seed);
void sim_destroy(sim_t *sim);
void sim_run_until(sim_t *sim, uint64_t t_ps);
uint64_t sim_now_ps(const sim_t *sim);
/* Sends a command line to a node and returns the reply text (valid until the next call). */
const char *sim_command(sim_t *sim, int node, const char *line);
air_t *sim_air(sim_t *sim);
locar_node_t *sim_node(sim_t *sim, int node);
/* statistics of the ranges node a reported about node b (indices) */
const sim_pair_t *sim_pair(const sim_t *sim, int a, int b);
/* first time node a listed node b as a neighbour (0 = never) */
uint64_t sim_discovered_ps(const sim_t *sim, int a, int b);
uint32_t sim_drops(const sim_t *sim, int a, int b);
/* +ERROR reports node printed */
uint32_t sim_errors(const sim_t *sim, int node);
/* echo every node's UART output to stdout, prefixed with its id */
void sim_set_echo(sim_t *sim, bool echo);
void sim_reset_pair_stats(sim_t *sim);

#endif
