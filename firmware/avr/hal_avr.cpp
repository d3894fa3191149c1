// The HAL (core/hal.h) on the ATmega328P with the Arduino core.
#include <Arduino.h>
#include <avr/interrupt.h>
#include <util/atomic.h>

#include "../core/hal.h"
#include "pins.h"

static volatile int32_t g_counts[3];
static volatile int8_t g_dir[3] = {1, 1, 1};
static volatile uint8_t g_prev;

#include "../core/encoder.h"

#if FALCON_ENCODER_QUADRATURE
// x2: every change of channel A counts, in the direction A xor B. Both ports are read first
// thing (B must be sampled within a quarter slot of the A edge).
ISR(PCINT1_vect) {
  uint8_t now = ENC_PORT_PIN;
  uint8_t b = ENC_B_PORT_PIN;
  now &= ENC_MASK;
  enc::count_x2(g_prev, now, (uint8_t)((b >> ENC_B_SHIFT) & ENC_MASK), g_counts);
  g_prev = now;
}
#else
ISR(PCINT1_vect) {
  uint8_t now = ENC_PORT_PIN & ENC_MASK;
  enc::count_rising_edges(g_prev, now, g_dir, g_counts);
  g_prev = now;
}
#endif

void hal_init() {
  for (uint8_t i = 0; i < 3; ++i) {
    pinMode(kDirPin[i], OUTPUT);
    digitalWrite(kDirPin[i], LOW);
    pinMode(kPwmPin[i], OUTPUT);
    digitalWrite(kPwmPin[i], LOW);
  }
  // Timer1 to 8-bit fast PWM, prescaler 64: about 977 Hz on D9, like Timer0 on D5/D6.
  TCCR1A = _BV(WGM10);
  TCCR1B = _BV(WGM12) | _BV(CS11) | _BV(CS10);
  // Encoder and homing inputs, no pull-ups (the AD620 amplifiers drive the lines).
  DDRC &= (uint8_t)~(ENC_MASK | (ENC_MASK << HOME_SHIFT));
  PORTC &= (uint8_t)~(ENC_MASK | (ENC_MASK << HOME_SHIFT));
#if FALCON_ENCODER_QUADRATURE
  DDRB &= (uint8_t)~ENC_B_MASK;  // channel B inputs, no pull-ups, no pin-change interrupt
  PORTB &= (uint8_t)~ENC_B_MASK;
#endif
  g_prev = ENC_PORT_PIN & ENC_MASK;
  PCMSK1 = ENC_MASK;
  PCIFR = _BV(PCIF1);
  PCICR |= _BV(PCIE1);
  pinMode(STATUS_LED_PIN, OUTPUT);
}

void hal_motor(uint8_t i, int16_t pwm) {
  uint8_t duty = (uint8_t)(pwm < 0 ? -pwm : pwm);
  digitalWrite(kDirPin[i], pwm < 0 ? LOW : HIGH);
  analogWrite(kPwmPin[i], duty);
}

int32_t hal_counts(uint8_t i) {
  int32_t c;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { c = g_counts[i]; }
  return c;
}

// The direction of a single-channel count; the quadrature build takes it from channel B.
void hal_set_count_dir(uint8_t i, int8_t dir) { g_dir[i] = dir; }

bool hal_home_active(uint8_t i) { return (PINC >> (HOME_SHIFT + i)) & 1; }

#ifdef FALCON_TEST_HOOKS
void hal_hang_for_test() {
  for (;;) {
  }
}
#endif

// hal_serial_*: in uart.cpp (the project's UART driver; the Arduino Serial is not linked).
