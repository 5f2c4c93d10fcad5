// NightHawk LED firmware for a Teensy (README.md). All logic is in led_core.c, which the host
// tests run; this file only wires it to the board.
#include "led_core.h"

// Any PWM-capable pin. The LED driver's dim input needs a pull-down: during reset and boot the
// pin floats, and that must read as dark.
#define LED_PWM_PIN 3

static struct led_core core;
static int written = -1;

void setup() {
  pinMode(LED_PWM_PIN, OUTPUT);
  analogWriteResolution(8);
  analogWrite(LED_PWM_PIN, LED_SAFE_DUTY);
  Serial.begin(115200);  // USB serial runs at USB speed; the rate only matches the driver's
  led_core_init(&core, millis());
}

void loop() {
  uint32_t now = millis();
  // Only what has arrived, so a fast sender cannot hold the watchdog check off.
  for (int n = Serial.available(); n > 0; n--) led_core_feed(&core, (uint8_t)Serial.read(), now);
  led_core_tick(&core, now);
  if (core.duty != written) {
    analogWrite(LED_PWM_PIN, core.duty);
    written = core.duty;
  }
  char line[LED_STATUS_MAX];
  size_t len = led_core_report(&core, now, line, sizeof line);
  // Dropped rather than waited for: a host that stops reading must not stall the watchdog.
  if (len > 0 && (size_t)Serial.availableForWrite() >= len) Serial.write((const uint8_t *)line, len);
}
