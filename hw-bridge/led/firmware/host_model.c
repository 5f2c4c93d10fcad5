/* The firmware core on the host: bytes from DEVICE (a tty, e.g. a pty's slave) or stdin, the
 * status line on stdout. It runs until killed, as the firmware does.
 *   usage: host_model [-s START_MS] [DEVICE]
 * -s starts millis() at START_MS, so a test can put the uint32 wrap inside its run. */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "led_core.h"

static uint64_t mono_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000u + (uint64_t)ts.tv_nsec / 1000000u;
}

static uint64_t base_ms;
static uint32_t start_ms;

/* Truncated to 32 bits like the Teensy's millis(), so it wraps the same way. */
static uint32_t millis(void) { return start_ms + (uint32_t)(mono_ms() - base_ms); }

int main(int argc, char **argv)
{
    int opt;
    while ((opt = getopt(argc, argv, "s:")) != -1) {
        if (opt != 's') {
            fprintf(stderr, "usage: %s [-s START_MS] [DEVICE]\n", argv[0]);
            return 2;
        }
        start_ms = (uint32_t)strtoul(optarg, NULL, 0);
    }
    int fd = STDIN_FILENO;
    if (optind < argc && (fd = open(argv[optind], O_RDWR | O_NOCTTY)) < 0) {
        perror(argv[optind]);
        return 2;
    }
    struct termios raw;
    if (isatty(fd) && tcgetattr(fd, &raw) == 0) {
        /* A cooked tty would echo, and turn '\r' into '\n': the core must see the bytes sent. */
        cfmakeraw(&raw);
        cfsetspeed(&raw, B115200);
        tcsetattr(fd, TCSANOW, &raw);
    }
    setvbuf(stdout, NULL, _IOLBF, 0);
    base_ms = mono_ms();
    struct led_core core;
    led_core_init(&core, millis());
    int open_fds = 1;
    for (;;) {
        uint32_t now = millis();
        led_core_tick(&core, now);
        char line[LED_STATUS_MAX];
        size_t len = led_core_report(&core, now, line, sizeof line);
        if (len > 0 && fwrite(line, 1, len, stdout) != len)
            return 1;
        struct pollfd p = {.fd = fd, .events = POLLIN};
        if (poll(&p, (nfds_t)open_fds, 5) <= 0 || !p.revents)
            continue;
        uint8_t buf[256];
        ssize_t got = read(fd, buf, sizeof buf);
        if (got > 0) {
            now = millis();
            for (ssize_t i = 0; i < got; i++)
                led_core_feed(&core, buf[i], now);
        } else if (got == 0 || (errno != EINTR && errno != EAGAIN)) {
            /* Hung up (the writer's pty master closed, or EOF): like an unplugged USB cable,
             * only the watchdog is left. */
            open_fds = 0;
        }
    }
}
