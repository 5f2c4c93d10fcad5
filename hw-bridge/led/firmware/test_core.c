/* Unit test of the core against a fake clock; built and run by test_firmware.py, with the
 * defaults and with the -D values of the fast variant. Exits non-zero on the first failure. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "led_core.h"

#define W LED_WATCHDOG_MS
#define CHECK(cond)                                                                        \
    do {                                                                                   \
        if (!(cond)) {                                                                     \
            fprintf(stderr, "%s:%d: CHECK(%s) failed at t=%lu duty=%u cmd=%u\n", __FILE__, \
                    __LINE__, #cond, (unsigned long)t, c.duty, c.cmd);                     \
            exit(1);                                                                       \
        }                                                                                  \
    } while (0)

static struct led_core c;
static uint32_t t;

static void send(const char *bytes, size_t n)
{
    for (size_t i = 0; i < n; i++)
        led_core_feed(&c, (uint8_t)bytes[i], t);
    led_core_tick(&c, t);
}
#define SEND(literal) send(literal, sizeof literal - 1)

/* Advances the clock by ms, ticking every millisecond as the firmware loop would. */
static void run(uint32_t ms)
{
    while (ms--)
        led_core_tick(&c, ++t);
}

static void setpoint(unsigned v)
{
    char line[8];
    send(line, (size_t)snprintf(line, sizeof line, "%u\n", v));
}

/* Keeps v for ms, re-sent every W/2 as the driver's heartbeat. */
static void hold(unsigned v, uint32_t ms)
{
    while (ms) {
        uint32_t step = ms < W / 2 ? ms : W / 2;
        run(step);
        if ((ms -= step))
            setpoint(v);
    }
}

static void parser(void)
{
    t = 1000;
    led_core_init(&c, t);
    CHECK(c.duty == LED_SAFE_DUTY && led_core_state(&c) == LED_WATCHDOG);
    SEND("17\n");
    CHECK(c.duty == 17 && c.cmd == 17 && led_core_state(&c) == LED_OK);
    SEND("0\r\n");
    CHECK(c.duty == 0);
    SEND("007\n");
    CHECK(c.duty == 7);
    SEND("1");
    SEND("2\n"); /* a line may arrive in pieces */
    CHECK(c.duty == 12);
    static const char *const bad[] = {"256\n", "999\n", "1000\n", "0012\n", "-1\n", "+1\n", " 5\n",
                                      "5 \n", "\n", "\r\n", "1\r2\n", "5\r\r\n", "12a\n", "0x10\n",
                                      "1.5\n", "\xff" "5\n", "\r5\n"};
    for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
        SEND("12\n");
        uint32_t before = c.rejected;
        send(bad[i], strlen(bad[i]));
        CHECK(c.duty == 12 && c.cmd == 12 && c.rejected == before + 1);
    }
    uint32_t before = c.rejected;
    send("4\0" "2\n", 4);
    CHECK(c.duty == 12 && c.rejected == before + 1);
    /* Far longer than any buffer could be: one rejection, and the next line parses. */
    static char noise[100000];
    for (size_t i = 0; i < sizeof noise; i++)
        noise[i] = i % 5 ? '9' : (char)(0x80 | i);
    before = c.rejected;
    send(noise, sizeof noise);
    CHECK(c.duty == 12);
    SEND("\n42\n");
    CHECK(c.duty == 42 && c.rejected == before + 1);
}

static void watchdog(uint32_t start)
{
    t = start;
    led_core_init(&c, t);
    SEND("100\n");
    run(W - 1);
    CHECK(c.duty == 100 && led_core_state(&c) == LED_OK);
    run(1);
    CHECK(c.duty == LED_SAFE_DUTY && led_core_state(&c) == LED_WATCHDOG);
    run(3 * W);
    CHECK(c.duty == LED_SAFE_DUTY);
    t += 0x90000000u; /* far past 2^31 without a line: still tripped */
    led_core_tick(&c, t);
    CHECK(c.duty == LED_SAFE_DUTY);
    SEND("60\n");
    CHECK(c.duty == 60 && led_core_state(&c) == LED_OK);
    /* Heartbeats keep it on; rejected lines are not heartbeats. */
    for (int i = 0; i < 20; i++) {
        run(W / 2);
        SEND("60\n");
        CHECK(c.duty == 60);
    }
    for (uint32_t i = 0; i < W; i++) {
        SEND("x\n");
        run(1);
    }
    CHECK(c.duty == LED_SAFE_DUTY);
}

static void derating(uint32_t start)
{
#if LED_DERATE_ABOVE_DUTY < 255
    const uint32_t after = LED_DERATE_AFTER_MS;
    t = start;
    led_core_init(&c, t);
    setpoint(LED_DERATE_ABOVE_DUTY); /* at the threshold is not above it */
    hold(LED_DERATE_ABOVE_DUTY, 2 * after);
    CHECK(c.duty == LED_DERATE_ABOVE_DUTY && led_core_state(&c) == LED_OK);
    setpoint(255);
    hold(255, after - 1);
    CHECK(c.duty == 255);
    run(1);
    CHECK(c.duty == LED_DERATE_TO_DUTY && led_core_state(&c) == LED_DERATED);
    hold(255, 3 * after); /* the heartbeat of the high command does not lift it */
    CHECK(c.duty == LED_DERATE_TO_DUTY && c.cmd == 255);
    run(W); /* and the latch outlives the watchdog */
    CHECK(c.duty == LED_SAFE_DUTY);
    setpoint(LED_DERATE_TO_DUTY + 1);
    CHECK(c.duty == LED_DERATE_TO_DUTY && led_core_state(&c) == LED_DERATED);
    setpoint(LED_DERATE_TO_DUTY); /* at or below the level lifts it */
    CHECK(c.duty == LED_DERATE_TO_DUTY && led_core_state(&c) == LED_OK);
    /* Only a continuous span counts: a dip to the threshold restarts it. */
    setpoint(255);
    hold(255, after / 2);
    setpoint(LED_DERATE_ABOVE_DUTY);
    run(1);
    setpoint(255);
    hold(255, after - 1);
    CHECK(c.duty == 255);
    run(1);
    CHECK(c.duty == LED_DERATE_TO_DUTY);
#else
    (void)start;
#endif
}

static void status(void)
{
    char line[LED_STATUS_MAX];
    t = 5;
    led_core_init(&c, t);
    CHECK(led_core_report(&c, t, line, sizeof line) > 0);
    char want[LED_STATUS_MAX];
    snprintf(want, sizeof want, "duty=%u cmd=%u state=watchdog rejected=0\n", LED_SAFE_DUTY, LED_SAFE_DUTY);
    CHECK(strcmp(line, want) == 0);
    CHECK(led_core_report(&c, t, line, sizeof line) == 0);
    SEND("9\n");
    CHECK(led_core_report(&c, t, line, sizeof line) > 0 && strcmp(line, "duty=9 cmd=9 state=ok rejected=0\n") == 0);
    SEND("bad\n");
    CHECK(led_core_report(&c, t, line, sizeof line) == 0);
    t += LED_STATUS_PERIOD_MS;
    CHECK(led_core_report(&c, t, line, sizeof line) > 0 && strcmp(line, "duty=9 cmd=9 state=ok rejected=1\n") == 0);
    CHECK(led_core_report(&c, t + LED_STATUS_PERIOD_MS, line, 10) == 0); /* never truncated */
    c.rejected = UINT32_MAX;
    t += LED_STATUS_PERIOD_MS;
    CHECK(led_core_report(&c, t, line, sizeof line) > 0);
    SEND("x\n"); /* the counter saturates */
    CHECK(c.rejected == UINT32_MAX);
}

int main(void)
{
    parser();
    watchdog(1000);
    watchdog(0xFFFFFFFFu - W / 2); /* the watchdog span straddles the uint32 wrap */
    derating(0);
    derating(0xFFFFFFFFu - LED_DERATE_AFTER_MS / 2);
    status();
    printf("core ok: watchdog_ms=%u derate_after_ms=%u\n", W, LED_DERATE_AFTER_MS);
    return 0;
}
