// The project's own UART0 driver for the ATmega328P (replaces the Arduino core's
// HardwareSerial): an RX interrupt into a 256-byte ring that counts what it cannot keep,
// and a lean TX path (a 128-byte ring drained by a short UDRE interrupt).
//
// Every received byte is either kept in the ring or counted: `rx_overflow` (the ring was
// full: the main loop fell behind) or, for bytes the hardware itself lost or garbled,
// `rx_hw_errors` (data overrun DOR0: the interrupt came too late, at least one byte lost;
// framing error FE0). No byte goes missing without a counter.
#pragma once

#include <stdint.h>

struct UartStats {
  uint16_t rx_overflow;   // bytes dropped because the receive ring was full
  uint16_t rx_hw_errors;  // hardware data overruns and framing errors (events)
};

void uart_init(uint32_t baud);
// The next received byte, or -1 when the ring is empty.
int16_t uart_read();
// Received bytes waiting in the ring.
uint8_t uart_available();
// Moves n <= uart_available() received bytes to dst (the parser's fast path).
void uart_read_into(uint8_t* dst, uint8_t n);
// Free bytes in the transmit ring.
uint8_t uart_tx_free();
// Queues n bytes for sending; all or nothing (false when they do not fit).
bool uart_write(const uint8_t* data, uint8_t n);
// The receive counters, read atomically.
UartStats uart_stats();
