// falcon-twin firmware for the Arduino Uno: the portable core (../core) over the AVR HAL.
#include <avr/wdt.h>

#include "../core/controller.h"
#include "../avr/pins.h"

void hal_init();

#ifndef FALCON_BAUD
#define FALCON_BAUD 1000000
#endif

// MCUSR is read before anything else runs; the hardware watchdog stays armed across a
// watchdog reset, so it is disabled here and re-armed in setup().
uint8_t g_reset_flags __attribute__((section(".noinit")));
void early_init() __attribute__((naked, used, section(".init3")));
void early_init() {
  g_reset_flags = MCUSR;
  MCUSR = 0;
  wdt_disable();
}

static Controller g_ctrl;

void setup() {
  hal_init();
  Serial.begin(FALCON_BAUD);
  g_ctrl.begin(micros(), g_reset_flags);
  wdt_enable(WDTO_250MS);  // a hung loop resets the board
}

void loop() {
  wdt_reset();
  if (Serial.available() > 0) {
    uint32_t now = micros();
    int b;
    // what is there and what comes meanwhile, at most 64 bytes: the loop below must run
    for (uint8_t k = 0; k < 64 && (b = Serial.read()) >= 0; ++k) g_ctrl.on_byte((uint8_t)b, now);
  }
  g_ctrl.poll(micros());
  static bool led = false;
  bool fault = g_ctrl.faults() != 0;
  if (fault != led) {  // digitalWrite costs ~80 cycles: only on a change
    led = fault;
    digitalWrite(STATUS_LED_PIN, led ? HIGH : LOW);
  }
}
