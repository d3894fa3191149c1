// The thin hardware abstraction the portable core calls. The AVR build implements it in
// firmware/avr/hal_avr.cpp; the native tests implement it with a fake in firmware/tests/.
#pragma once

#include <stdint.h>

// Drives motor i: |pwm| in 0..PROTO_PWM_MAX is the duty, the sign sets the direction pin.
void hal_motor(uint8_t i, int16_t pwm);
// The encoder counter of motor i (incremented in the pin-change interrupt), read atomically.
int32_t hal_counts(uint8_t i);
// The direction (+1 or -1) the interrupt adds for each rising edge of encoder i.
void hal_set_count_dir(uint8_t i, int8_t dir);
// True while the homing sensor of motor i is active.
bool hal_home_active(uint8_t i);
// Queues n bytes for the serial port; false (nothing queued) when they do not fit.
bool hal_serial_write(const uint8_t* data, uint8_t n);
// Free bytes in the serial transmit buffer.
uint8_t hal_serial_tx_free();
// Receive losses so far: bytes dropped because the receive ring was full, and hardware
// overrun / framing-error events (avr/uart.cpp counts both in its interrupt).
void hal_serial_rx_lost(uint16_t* overflow, uint16_t* hw_errors);
#ifdef FALCON_TEST_HOOKS
// Never returns: the main loop hangs until the hardware watchdog resets the board.
void hal_hang_for_test();
#endif
