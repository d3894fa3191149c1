// Pin map of the prototype (Arduino Uno, two stacked DFRobot 2x2A motor shields).
// See firmware/README.md for the wiring and how motor 3 avoids the shields' pin clash.
#pragma once

#include <stdint.h>

// Motor drive: PWM (speed) pin and direction pin per motor. Shield A drives motors 1-2 on
// its native pins (E1=D5, M1=D4, E2=D6, M2=D7). Shield B's D4-D7 header pins are not
// plugged in (bent out); its E1/M1 inputs are wired to D9 (PWM, OC1A) and D8.
static const uint8_t kPwmPin[3] = {5, 6, 9};
static const uint8_t kDirPin[3] = {4, 7, 8};

// Encoders: channel A on A0-A2 = PC0-PC2 (PCINT8-10, one pin-change interrupt, PCINT1_vect).
// Homing sensors: A3-A5 = PC3-PC5, polled every control tick.
#define ENC_PORT_PIN PINC
#define ENC_MASK 0x07
// Quadrature build: channel B of encoders 1-3 on D10-D12 = PB2-PB4 (the PCINT0 bank, unused:
// x2 decoding reads it in the channel-A interrupt, one port read). D2, D3 stay free.
#define ENC_B_PORT_PIN PINB
#define ENC_B_SHIFT 2
#define ENC_B_MASK (ENC_MASK << ENC_B_SHIFT)
#define HOME_SHIFT 3
#define STATUS_LED_PIN 13
