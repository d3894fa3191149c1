// The Uno's motor outputs as both emulator hosts read them (falcon_sim.c, free-running, and
// falcon_cosim.c, lockstep): ATmega328P data-space register addresses and the signed PWM duty
// of each motor from the timer registers and direction pins. The pin map is the firmware's
// (firmware/avr/pins.h, firmware/README.md).
#ifndef FALCON_SIM_BOARD_PINS_H
#define FALCON_SIM_BOARD_PINS_H

#include <math.h>
#include <stdint.h>

#define F_CPU 16000000u
#define N_MOTORS 3

// Input pins the plant drives (firmware/avr/pins.h): encoder channel A of motor i on PC<i>
// (A0-A2), its homing sensor on PC<3+i> (A3-A5), channel B on PB<2+i> (D10-D12, read by the
// quadrature build only; a single-channel build leaves those pins unconnected inputs).
#define ENC_A_PORT 'C'
#define HOME_PORT 'C'
#define HOME_BIT0 3
#define ENC_B_PORT 'B'
#define ENC_B_BIT0 2
#define PORTC_DRIVEN 0x3F  // PC0-PC5
#define PORTB_DRIVEN 0x1C  // PB2-PB4

// Encoder levels at a motor-shaft position of `phase` slot pitches: channel A high over the
// first half of each pitch, channel B a quarter pitch later (high over [1/4, 3/4)), so turning
// forward A rises while B is low (the firmware's x2 decoder: direction = A xor B).
static inline int enc_level_a(double phase) { return (phase - floor(phase)) < 0.5; }
static inline int enc_level_b(double phase) {
  double q = phase - 0.25;
  return (q - floor(q)) < 0.5;
}

// ATmega328P data-space addresses of the registers the plant reads.
#define R_PORTB 0x25
#define R_PORTD 0x2B
#define R_TCCR0A 0x44
#define R_OCR0A 0x47
#define R_OCR0B 0x48
#define R_TCCR1A 0x80
#define R_OCR1AL 0x88

// Signed duty of motor i (-1..1) from the MCU's data space `d`.
static inline double read_duty(const uint8_t* d, int i) {
  int connected, ocr, out, dir;
  switch (i) {
    case 0:  // D5 = PD5, OC0B; direction D4 = PD4
      connected = d[R_TCCR0A] & 0x20; ocr = d[R_OCR0B]; out = (d[R_PORTD] >> 5) & 1;
      dir = (d[R_PORTD] >> 4) & 1; break;
    case 1:  // D6 = PD6, OC0A; direction D7 = PD7
      connected = d[R_TCCR0A] & 0x80; ocr = d[R_OCR0A]; out = (d[R_PORTD] >> 6) & 1;
      dir = (d[R_PORTD] >> 7) & 1; break;
    default:  // D9 = PB1, OC1A; direction D8 = PB0
      connected = d[R_TCCR1A] & 0x80; ocr = d[R_OCR1AL]; out = (d[R_PORTB] >> 1) & 1;
      dir = d[R_PORTB] & 1; break;
  }
  // fast PWM: duty (OCR + 1) / 256 while the compare output is connected, else the pin level
  double duty = connected ? (ocr + 1) / 256.0 : (double)out;
  return dir ? duty : -duty;
}

#endif
