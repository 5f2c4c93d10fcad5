/* NightHawk LED firmware core: line parser, watchdog and time-at-power derating.
 * Portable C (no Arduino headers) so the Teensy sketch, the host model and the unit test run
 * the very same code. Protocol and defaults: README.md. */
#ifndef LED_CORE_H
#define LED_CORE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Every default may be overridden with -D; see README.md for where each comes from. */
#ifndef LED_WATCHDOG_MS
#define LED_WATCHDOG_MS 500u
#endif
#ifndef LED_SAFE_DUTY
#define LED_SAFE_DUTY 0u
#endif
#ifndef LED_DERATE_ABOVE_DUTY
#define LED_DERATE_ABOVE_DUTY 204u
#endif
#ifndef LED_DERATE_AFTER_MS
#define LED_DERATE_AFTER_MS 60000u
#endif
#ifndef LED_DERATE_TO_DUTY
#define LED_DERATE_TO_DUTY 128u
#endif
#ifndef LED_STATUS_PERIOD_MS
#define LED_STATUS_PERIOD_MS 100u
#endif

/* Big enough for the longest status line, with a counter at UINT32_MAX. */
#define LED_STATUS_MAX 80

enum led_state { LED_OK, LED_WATCHDOG, LED_DERATED };

struct led_core {
    uint8_t cmd;          /* last valid setpoint */
    uint8_t duty;         /* what the PWM pin gets */
    bool tripped;         /* no valid line for LED_WATCHDOG_MS (or none yet since boot) */
    bool derated;         /* latched until a setpoint <= LED_DERATE_TO_DUTY */
    bool above;           /* duty > LED_DERATE_ABOVE_DUTY since above_since_ms */
    uint32_t last_valid_ms;
    uint32_t above_since_ms;
    uint32_t rejected;
    /* Parser: the value so far and its digit count; bad = the line is already rejected. */
    uint16_t value;
    uint8_t digits;
    bool cr;
    bool bad;
    /* What the last status line said, so a change is reported at once. */
    bool reported;
    uint8_t rep_duty, rep_cmd;
    enum led_state rep_state;
    uint32_t rep_ms;
};

void led_core_init(struct led_core *c, uint32_t now_ms);
/* One received byte; a valid line takes effect at once. */
void led_core_feed(struct led_core *c, uint8_t byte, uint32_t now_ms);
/* Call at least every few ms: the watchdog and the derating run here. */
void led_core_tick(struct led_core *c, uint32_t now_ms);
enum led_state led_core_state(const struct led_core *c);
/* Writes the status line (with '\n') into buf when duty, cmd or state changed or
 * LED_STATUS_PERIOD_MS passed; returns its length, or 0 when nothing is due (or size is short). */
size_t led_core_report(struct led_core *c, uint32_t now_ms, char *buf, size_t size);

#ifdef __cplusplus
}
#endif
#endif
