/* T_UWB lookup table for a maximum node density (nodes in one collision domain, all in range).
 *
 * Derived by the in-process simulation, which runs this firmware's scheduler and DS-TWR over the
 * simulated air with collisions:
 *     build/firmware-host/ports/host/locar_sim table --seconds 20 --seed 1
 * For each density, T_UWB is the smallest period (from 20, 25, 30, 40, 50, 60, 70, 80, 100, 120, 150,
 * 200, 250, 300, 400, 500 ms) at which at least 90 % of the polls produce a range; the third column is
 * the per-neighbour range rate that results (ranges a node reports about one neighbour per second,
 * both roles, in milli-Hertz). The test sim_rates checks the simulation still matches this table.
 * Output of: locar_sim table --seconds 20 --seed 1 --min-success 0.9 */
#include "locar/sched.h"

const tuwb_entry_t TUWB_TABLE[] = {
    {2, 20, 96400}, /* success 0.994 */
    {3, 20, 31192}, /* success 0.960 */
    {4, 20, 15858}, /* success 0.942 */
    {6, 20, 6795}, /* success 0.911 */
    {8, 40, 3392}, /* success 0.907 */
    {10, 60, 2023}, /* success 0.902 */
    {12, 80, 1359}, /* success 0.902 */
    {16, 150, 670}, /* success 0.915 */
    {20, 200, 418}, /* success 0.926 */
    {24, 250, 284}, /* success 0.924 */
    {32, 400, 142}, /* success 0.938 */
};
const uint8_t TUWB_TABLE_LEN = sizeof TUWB_TABLE / sizeof TUWB_TABLE[0];
