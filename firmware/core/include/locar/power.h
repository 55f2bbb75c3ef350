/* Power states (paper section 5.1) and an energy estimate from the board's figures.
 *   OFF    BLE and UWB off (only the UART listens)
 *   IDLE   duty-cycled BLE scanning and advertising, UWB radio off           ~10 mW
 *   ACTIVE UWB on (ranging) and continuous BLE scanning                       ~800 mW
 * A node is ACTIVE while it wants ranging itself (AT+STARTUWB) or while a neighbour that wants ranging
 * was heard within the timeout; otherwise IDLE (or OFF when BLE is stopped). */
#ifndef LOCAR_POWER_H
#define LOCAR_POWER_H
#include <stdbool.h>
#include <stdint.h>

#define POWER_IDLE_MW 10u
#define POWER_ACTIVE_MW 800u
#define POWER_OFF_MW 10u /* no separate board figure: counted like idle, an upper bound */
#define IDLE_SCAN_WINDOW_MS 60u
#define IDLE_SCAN_INTERVAL_MS 200u

typedef enum { PWR_OFF = 0, PWR_IDLE = 1, PWR_ACTIVE = 2 } pwr_state_t;

typedef struct {
    pwr_state_t state;
    uint64_t since_us;
    uint64_t time_us[3];
    uint32_t transitions;
} power_t;

void power_init(power_t *p, pwr_state_t initial, uint64_t now_us);
pwr_state_t power_decide(bool ble_on, bool uwb_wish, bool woken);
/* returns true if the state changed */
bool power_set(power_t *p, pwr_state_t state, uint64_t now_us);
uint64_t power_time_in_us(const power_t *p, pwr_state_t state, uint64_t now_us);
/* energy since boot in millijoules */
uint64_t power_energy_mj(const power_t *p, uint64_t now_us);
const char *power_state_name(pwr_state_t s);

#endif
