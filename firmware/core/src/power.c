#include "locar/power.h"

#include <string.h>

void power_init(power_t *p, pwr_state_t initial, uint64_t now_us)
{
    memset(p, 0, sizeof *p);
    p->state = initial;
    p->since_us = now_us;
}

pwr_state_t power_decide(bool ble_on, bool uwb_wish, bool woken)
{
    if (uwb_wish) return PWR_ACTIVE; /* STARTUWB implies BLE */
    if (!ble_on) return PWR_OFF;
    return woken ? PWR_ACTIVE : PWR_IDLE;
}

bool power_set(power_t *p, pwr_state_t state, uint64_t now_us)
{
    if (state == p->state) return false;
    p->time_us[p->state] += now_us - p->since_us;
    p->since_us = now_us;
    p->state = state;
    p->transitions++;
    return true;
}

uint64_t power_time_in_us(const power_t *p, pwr_state_t state, uint64_t now_us)
{
    uint64_t t = p->time_us[state];
    if (state == p->state) t += now_us - p->since_us;
    return t;
}

uint64_t power_energy_mj(const power_t *p, uint64_t now_us)
{
    static const uint32_t mw[3] = {POWER_OFF_MW, POWER_IDLE_MW, POWER_ACTIVE_MW};
    uint64_t uj = 0; /* mW * us = nJ; accumulate in nJ/1000 */
    for (int s = 0; s < 3; s++) uj += power_time_in_us(p, (pwr_state_t)s, now_us) * mw[s] / 1000u;
    return uj / 1000u;
}

const char *power_state_name(pwr_state_t s)
{
    switch (s) {
    case PWR_OFF: return "off";
    case PWR_IDLE: return "idle";
    case PWR_ACTIVE: return "active";
    }
    return "unknown";
}
