/* Internal interface between the node's modules (node.c: radios, ranging, power, reports;
 * node_commands.c: the AT command handlers). Not part of the public core API. */
#ifndef LOCAR_NODE_INTERNAL_H
#define LOCAR_NODE_INTERNAL_H
#include "locar/node.h"

uint32_t node_now_ms(const locar_node_t *n);
uint64_t node_now_us(const locar_node_t *n);
settings_t *node_cfg(locar_node_t *n);
void node_emit_frame(locar_node_t *n, uint8_t type, const uint8_t *payload, size_t len);
void node_emit_text(locar_node_t *n, const char *text, size_t len);
bool node_binary(locar_node_t *n);
void node_emit_error(locar_node_t *n, uint8_t code, const char *text);
/* brings radios, scanning and timers in line with the wanted power state */
void node_apply_state(locar_node_t *n);
void node_update_advert(locar_node_t *n);
void node_update_leds(locar_node_t *n);
void node_uwb_apply(locar_node_t *n, bool on);
void node_stop_polling(locar_node_t *n);
void node_arm_poll(locar_node_t *n, uint32_t delay_us);

#endif
