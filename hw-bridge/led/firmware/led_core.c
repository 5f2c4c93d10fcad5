#include "led_core.h"

#include <stdio.h>

/* Unsigned differences of uint32 millis are exact across the wrap only for spans below 2^31. */
_Static_assert(LED_WATCHDOG_MS > 0 && LED_WATCHDOG_MS < 0x80000000u, "LED_WATCHDOG_MS");
_Static_assert(LED_DERATE_AFTER_MS > 0 && LED_DERATE_AFTER_MS < 0x80000000u, "LED_DERATE_AFTER_MS");
_Static_assert(LED_STATUS_PERIOD_MS > 0 && LED_STATUS_PERIOD_MS < 0x80000000u, "LED_STATUS_PERIOD_MS");
/* The derated level must be below the threshold (or derating would never end the heat-up), and
 * the safe level, held unattended for as long as the host is gone, must be no hotter. */
_Static_assert(LED_SAFE_DUTY <= LED_DERATE_TO_DUTY && LED_DERATE_TO_DUTY <= LED_DERATE_ABOVE_DUTY &&
                   LED_DERATE_ABOVE_DUTY <= 255u,
               "need LED_SAFE_DUTY <= LED_DERATE_TO_DUTY <= LED_DERATE_ABOVE_DUTY <= 255");

static void apply(struct led_core *c, uint32_t now_ms)
{
    uint8_t duty = c->tripped ? (uint8_t)LED_SAFE_DUTY : c->cmd;
    if (!c->tripped && c->derated && duty > LED_DERATE_TO_DUTY)
        duty = (uint8_t)LED_DERATE_TO_DUTY;
    c->duty = duty;
    if (duty <= LED_DERATE_ABOVE_DUTY)
        c->above = false;
    else if (!c->above) {
        c->above = true;
        c->above_since_ms = now_ms;
    }
}

void led_core_init(struct led_core *c, uint32_t now_ms)
{
    *c = (struct led_core){0};
    /* Dark from boot until the host speaks: a reset must not bring back the last duty. */
    c->tripped = true;
    c->cmd = (uint8_t)LED_SAFE_DUTY;
    c->last_valid_ms = now_ms;
    apply(c, now_ms);
}

static void end_line(struct led_core *c, uint32_t now_ms)
{
    if (c->bad || c->digits == 0 || c->value > 255) {
        if (c->rejected < UINT32_MAX)
            c->rejected++;
    } else {
        c->cmd = (uint8_t)c->value;
        c->last_valid_ms = now_ms;
        c->tripped = false;
        if (c->cmd <= LED_DERATE_TO_DUTY)
            c->derated = false;
        apply(c, now_ms);
    }
    c->value = 0;
    c->digits = 0;
    c->cr = false;
    c->bad = false;
}

void led_core_feed(struct led_core *c, uint8_t byte, uint32_t now_ms)
{
    /* No line buffer: the value is built digit by digit, so no input can overflow anything. */
    if (byte == '\n') {
        end_line(c, now_ms);
        return;
    }
    if (c->cr) /* '\r' is accepted only right before '\n' */
        c->bad = true;
    if (byte == '\r')
        c->cr = true;
    else if (byte >= '0' && byte <= '9' && c->digits < 3) {
        c->value = (uint16_t)(c->value * 10u + (uint16_t)(byte - '0'));
        c->digits++;
    } else
        c->bad = true;
}

void led_core_tick(struct led_core *c, uint32_t now_ms)
{
    /* Both conditions latch, so a span never needs measuring past 2^31 ms. */
    if (!c->tripped && (uint32_t)(now_ms - c->last_valid_ms) >= LED_WATCHDOG_MS)
        c->tripped = true;
    if (c->above && (uint32_t)(now_ms - c->above_since_ms) >= LED_DERATE_AFTER_MS)
        c->derated = true;
    apply(c, now_ms);
}

enum led_state led_core_state(const struct led_core *c)
{
    if (c->tripped)
        return LED_WATCHDOG;
    return c->derated ? LED_DERATED : LED_OK;
}

size_t led_core_report(struct led_core *c, uint32_t now_ms, char *buf, size_t size)
{
    static const char *const names[] = {"ok", "watchdog", "derated"};
    enum led_state state = led_core_state(c);
    /* Rejections show in the periodic line only: garbage input must not multiply into output. */
    bool changed = !c->reported || c->rep_duty != c->duty || c->rep_cmd != c->cmd || c->rep_state != state;
    if (!changed && (uint32_t)(now_ms - c->rep_ms) < LED_STATUS_PERIOD_MS)
        return 0;
    int n = snprintf(buf, size, "duty=%u cmd=%u state=%s rejected=%lu\n", (unsigned)c->duty,
                     (unsigned)c->cmd, names[state], (unsigned long)c->rejected);
    if (n < 0 || (size_t)n >= size)
        return 0;
    c->reported = true;
    c->rep_duty = c->duty;
    c->rep_cmd = c->cmd;
    c->rep_state = state;
    c->rep_ms = now_ms;
    return (size_t)n;
}
