// falcon-twin firmware for the Arduino Uno: the portable core (../core) over the AVR HAL
// and the project's UART driver (../avr/uart.*; the Arduino core's Serial is not used).
#include <avr/io.h>
#include <avr/wdt.h>

#include "../core/controller.h"
#include "../core/reset_cause.h"
#include "../avr/pins.h"
#include "../avr/uart.h"

void hal_init();

#ifndef FALCON_BAUD
#define FALCON_BAUD 1000000
#endif

// ---- the first instructions after reset (.init0, before the C runtime) --------------------
// 1. The motor pins go low and become outputs: from reset until here the ATmega's pins are
//    inputs (high impedance) and the shields' E (enable/PWM) and M (direction) inputs float
//    (firmware/README.md, "Stop path"). The pins are hard-coded here (sbi/cbi need constant
//    port bits); tests/test_core.cpp checks that pins.h still names these pins.
// 2. The reset cause: MCUSR, and r2, where Optiboot >= 5 hands over the MCUSR it read (the
//    C runtime does not touch r2 before main, but C code may: it is saved here, first).
// Only sbi/cbi/in/sts: no register is assumed zero yet (r1 is cleared in .init2).
uint8_t g_mcusr __attribute__((section(".noinit")));
uint8_t g_r2 __attribute__((section(".noinit")));
extern "C" void falcon_init0() __attribute__((naked, used, section(".init0")));
extern "C" void falcon_init0() {
  __asm__ __volatile__(
      "cbi %[portd], 4\n\t"  // D4 M1, D5 E1, D6 E2, D7 M2: low
      "cbi %[portd], 5\n\t"
      "cbi %[portd], 6\n\t"
      "cbi %[portd], 7\n\t"
      "cbi %[portb], 0\n\t"  // D8 M (shield B), D9 E (shield B): low
      "cbi %[portb], 1\n\t"
      "sbi %[ddrd], 4\n\t"  // and driven
      "sbi %[ddrd], 5\n\t"
      "sbi %[ddrd], 6\n\t"
      "sbi %[ddrd], 7\n\t"
      "sbi %[ddrb], 0\n\t"
      "sbi %[ddrb], 1\n\t"
      "sts %[r2], r2\n\t"
      "in r24, %[mcusr]\n\t"
      "sts %[saved], r24\n\t"
      : [r2] "=m"(g_r2), [saved] "=m"(g_mcusr)
      : [portd] "I"(_SFR_IO_ADDR(PORTD)),
      [ddrd] "I"(_SFR_IO_ADDR(DDRD)), [portb] "I"(_SFR_IO_ADDR(PORTB)),
      [ddrb] "I"(_SFR_IO_ADDR(DDRB)), [mcusr] "I"(_SFR_IO_ADDR(MCUSR))
      : "r24");
}

// After a watchdog reset the watchdog stays armed (WDRF forces WDE, 16 ms): clear the flags
// and disable it before the C runtime's constructors run; setup() re-arms it.
void early_init() __attribute__((naked, used, section(".init3")));
void early_init() {
  MCUSR = 0;
  wdt_disable();
}

static Controller g_ctrl;

void setup() {
  hal_init();
  uart_init(FALCON_BAUD);
  g_ctrl.begin(micros(), rst::resolve(g_mcusr, g_r2));
  wdt_enable(WDTO_120MS);  // a hung loop resets the board; the reset drives the motors low
}

// The longest time from one poll() to the next, less one parse step: poll() (a control tick
// and telemetry: 0.36 ms measured, 0.68 ms under line-rate garbage at 1 Mbaud, whose receive
// interrupts take the difference) and the parse phase share it, so a long tick
// leaves less for parsing and the loop gap stays below the 2 ms control period. (Counting the
// 1 ms from the end of poll() gave gaps of 1.99-2.05 ms under that garbage, measured.)
static const uint16_t kMaxLoopUs = 1000;

// Telemetry goes out from poll() only, once a loop. Sent from inside the parse loop as well
// (when due and fewer than 24 bytes waited), it gave no higher closed-loop rate (1240-1301
// against 1253-1258 cycles/s) and with three encoders at 20 kHz 4 of 14 runs lost received
// bytes (rx overflow 145-316) and control ticks; sent whenever due, a PC answering every 0.5 ms frame overflowed the ring
// and the link collapsed (measured).

void loop() {
  wdt_reset();
  uint32_t start = micros();
  g_ctrl.poll(start);  // control tick when due, link watchdog, telemetry, parser timeout
  // The parse loop's clock starts after poll(): a control tick takes about 0.25 ms, and
  // bytes stamped with the time before it fed the link watchdog that much too early (it
  // tripped up to 0.14 ms before the watchdog period after the last byte, measured).
  uint32_t now = micros();
  // Then received bytes, in bounded steps, until the next control tick is due or the loop
  // has used kMaxLoopUs. Timer0 (prescaler 64, 4 us a count, the clock micros() reads) times
  // it with one register read per step, summed in 16 bits (a step is far below the 1 ms an
  // 8-bit count wraps in, so no wrap is missed). The deadline is checked before every step:
  // a slice of the parser's re-scan (PROTO_PARSE_BUDGET units), one byte or one fast-path
  // copy. The longest, a slice that ends in a failed CRC, took up to
  // 0.58 ms under line-rate SYNC-dense garbage; the longest loop gap there was 1.36-1.54 ms
  // (tests/test_firmware_stop.py, measured).
  uint32_t left = g_ctrl.us_until_tick(now);
  uint32_t used = now - start;
  uint32_t cap = used < kMaxLoopUs ? kMaxLoopUs - used : 0;
  if (left > cap) left = cap;
  uint16_t budget = (uint16_t)(left / 4);
  uint8_t prev = TCNT0;
  uint16_t elapsed = 0;
  for (bool first = true;; first = false) {
    uint8_t c = TCNT0;
    elapsed = (uint16_t)(elapsed + (uint8_t)(c - prev));
    prev = c;
    if (elapsed >= budget && !first) break;  // at least one step a loop: parsing never starves
    uint32_t t = now + 4u * elapsed;  // the byte's time, within 4 us, without micros()
    if (g_ctrl.rx_pending()) {
      g_ctrl.rx_resume(t);
      continue;
    }
    // The fast path: the body of a frame whose LEN is in is copied from the ring as it is
    // (no per-byte parser step); the CRC is checked once, on its last byte. Only when no
    // re-scan is pending (bulk_need is 0 then), so the bytes keep their order.
    uint8_t need = g_ctrl.rx_bulk_need(t);
    if (need) {
      uint8_t avail = uart_available();
      if (!avail) break;
      if (avail > need) avail = need;
      uart_read_into(g_ctrl.rx_bulk_dst(), avail);
      g_ctrl.rx_bulk_done(avail, t);
      continue;
    }
    int16_t b = uart_read();
    if (b < 0) break;
    g_ctrl.rx_byte((uint8_t)b, t);
  }
  static bool led = false;
  bool fault = g_ctrl.faults() != 0;
  if (fault != led) {  // digitalWrite costs ~80 cycles: only on a change
    led = fault;
    digitalWrite(STATUS_LED_PIN, led ? HIGH : LOW);
  }
}
