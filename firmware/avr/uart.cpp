// UART0 driver, see uart.h. Also the serial part of the HAL (core/hal.h: hal_serial_*).
#include "uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "../core/hal.h"

namespace {

// RX: 256 bytes, so the u8 indices wrap by themselves (255 usable). TX: 128 bytes.
const uint8_t kTxMask = 127;
volatile uint8_t rx_buf[256];
volatile uint8_t rx_head, rx_tail;  // ISR writes head, the loop advances tail
volatile uint8_t tx_buf[kTxMask + 1];
volatile uint8_t tx_head, tx_tail;  // the loop writes head, the ISR advances tail
volatile uint16_t rx_overflow, rx_hw_errors;
const uint8_t kRxResume = 128;  // free bytes before a full ring takes bytes again (half)
bool rx_shedding;  // the ISR's own: dropping until kRxResume are free

}  // namespace

ISR(USART_RX_vect) {
  uint8_t status = UCSR0A;  // read before UDR0: the flags belong to the byte in UDR0
  uint8_t b = UDR0;
  if (status & (_BV(FE0) | _BV(DOR0))) ++rx_hw_errors;
  uint8_t h = rx_head;
  uint8_t used = (uint8_t)(h - rx_tail);
  // The ring is full: the byte is dropped and counted, never silently lost. Once full, the
  // ring takes bytes again only when kRxResume are free, so what it keeps comes in runs
  // long enough to hold whole frames. Back-to-back setpoints at 1 Mbaud (5263 frames/s),
  // accepted per firmware second, measured: 9-20 taking single bytes whenever one was free
  // (nearly every frame cut), 1040-1080 with runs of 64, 1190-1235 with runs of 128.
  if (rx_shedding) {
    if (used > 255 - kRxResume) {
      ++rx_overflow;
      return;
    }
    rx_shedding = false;
  }
  if (used == 255) {
    ++rx_overflow;
    rx_shedding = true;
    return;
  }
  rx_buf[h] = b;
  rx_head = (uint8_t)(h + 1);
}

ISR(USART_UDRE_vect) {
  uint8_t t = tx_tail;
  if (t != tx_head) {
    UDR0 = tx_buf[t];
    t = (uint8_t)((t + 1) & kTxMask);
    tx_tail = t;
  }
  if (t == tx_head) UCSR0B &= (uint8_t)~_BV(UDRIE0);  // nothing left: quiet until the next write
}

void uart_init(uint32_t baud) {
  // Double speed (U2X0), the divisor the Arduino core picks too: 1 at 1 Mbaud (exact),
  // 16 at 115200 (117647 baud, +2.1 %).
  uint16_t ubrr = (uint16_t)((F_CPU / 4 / baud - 1) / 2);
  UCSR0A = _BV(U2X0);
  UBRR0H = (uint8_t)(ubrr >> 8);
  UBRR0L = (uint8_t)ubrr;
  UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);  // 8N1
  rx_head = rx_tail = 0;
  rx_shedding = false;
  tx_head = tx_tail = 0;
  UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

int16_t uart_read() {
  uint8_t t = rx_tail;
  if (t == rx_head) return -1;
  uint8_t b = rx_buf[t];
  rx_tail = (uint8_t)(t + 1);
  return b;
}

uint8_t uart_available() { return (uint8_t)(rx_head - rx_tail); }

void uart_read_into(uint8_t* dst, uint8_t n) {
  uint8_t t = rx_tail;
  const volatile uint8_t* src = rx_buf;
  for (; n; --n) *dst++ = src[t++];  // the u8 index wraps with the 256-byte ring
  rx_tail = t;  // one byte store: the ISR sees the room all at once
}

uint8_t uart_tx_free() {
  return (uint8_t)(kTxMask - ((uint8_t)(tx_head - tx_tail) & kTxMask));
}

bool uart_write(const uint8_t* data, uint8_t n) {
  if (n > uart_tx_free()) return false;
  uint8_t h = tx_head;
  for (uint8_t k = 0; k < n; ++k) {
    tx_buf[h] = data[k];
    h = (uint8_t)((h + 1) & kTxMask);
  }
  tx_head = h;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { UCSR0B |= _BV(UDRIE0); }
  return true;
}

UartStats uart_stats() {
  UartStats s;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    s.rx_overflow = rx_overflow;
    s.rx_hw_errors = rx_hw_errors;
  }
  return s;
}

// ---- core/hal.h, serial part ------------------------------------------------------------
uint8_t hal_serial_tx_free() { return uart_tx_free(); }
bool hal_serial_write(const uint8_t* data, uint8_t n) { return uart_write(data, n); }
void hal_serial_rx_lost(uint16_t* overflow, uint16_t* hw_errors) {
  UartStats s = uart_stats();
  *overflow = s.rx_overflow;
  *hw_errors = s.rx_hw_errors;
}
