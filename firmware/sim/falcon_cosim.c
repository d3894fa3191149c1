// falcon_cosim: the emulated board (the firmware ELF in simavr, ATmega328P at 16 MHz) in
// lockstep with an external plant (falcon_twin/backends/hil.py steps MuJoCo).
//
//   falcon_cosim FIRMWARE.elf [--slots N] [--ratio R] [--home-angle A,B,C]
//                [--theta0 A,B,C] [--sub-cycles N]
//
// Binary protocol on stdin/stdout, little-endian, one exchange per time slice:
//   request  (host <- plant): u8 type, u32 cycles, f64 theta_end[3], u32 n, u8 bytes[n]
//            type 1 = STEP: run the MCU for `cycles`, the joint angles moving linearly from
//            the previous slice's end to theta_end (rad, joint side); bytes[] enter the UART
//            receive queue of the MCU (fed while it does not signal XOFF).
//            type 2 = RESET the MCU (the plant keeps its state), type 3 = QUIT.
//   reply    (host -> plant): u64 cycle, f64 duty[3], u32 status, u32 n, u8 bytes[n]
//            duty: the signed PWM duty of each motor at the end of the slice, read from the
//            timer registers and direction pins (fast PWM: (OCR + 1) / 256 while the compare
//            output is connected, else the pin level); bytes: what the MCU transmitted.
//            status bit 0: the firmware stopped (crash or sleep with interrupts off).
// Encoder pins: channel A on PC0-PC2 (A0-A2), high over the first half of each slot pitch;
// channel B on PB2-PB4 (D10-D12), a quarter slot pitch later (board_pins.h); `slots` per
// motor turn at motor angle = ratio * joint angle. Each encoder pin switches at the cycle its
// quarter-pitch boundary is crossed (the joint angle moving linearly through the slice), not
// on the pin-update grid, so A and B never switch together however fast the plant turns.
// Homing sensors PC3-PC5: active (high) while the joint angle is at or below its home angle,
// updated every --sub-cycles, like the UART receive feed. The pin map is the firmware's
// (firmware/avr/pins.h); see also firmware/sim/falcon_sim.c, the free-running emulator.
#define _GNU_SOURCE
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_cycle_timers.h>

#include "board_pins.h"


static avr_t* avr;
static avr_irq_t* uart_in;
static int uart_xoff;
static avr_irq_t* pin_irq[2 * N_MOTORS];  // PC0-PC5: channel A, homing sensors
static avr_irq_t* pin_b_irq[N_MOTORS];     // PB2-PB4: channel B
static uint8_t portc_external, portb_external;
static int level[N_MOTORS], level_b[N_MOTORS], home[N_MOTORS];
static double slots = 320, ratio = 110.0 / 14.25, home_angle[N_MOTORS] = {0, 0, 0};
static double theta_start[N_MOTORS], theta_end[N_MOTORS];
static avr_cycle_count_t slice_start, slice_cycles = 1, sub_cycles = 64;
static avr_cycle_count_t next_feed;  // next UART feed and homing-pin update
static uint8_t inq[1 << 16];
static size_t in_head, in_len;
static uint8_t outq[1 << 16];
static size_t out_len;

static void set_external(void) {
  // simavr's notion of the externally driven levels (PC0-PC5, PB2-PB4), kept in sync with
  // the pins driven here so its pull-up handling never overwrites them
  avr_ioport_external_t e;
  e.name = ENC_A_PORT;
  e.mask = PORTC_DRIVEN;
  e.value = portc_external;
  avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(ENC_A_PORT), &e);
  e.name = ENC_B_PORT;
  e.mask = PORTB_DRIVEN;
  e.value = portb_external;
  avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(ENC_B_PORT), &e);
}

static void drive_pin(int bit, int lvl) {  // port C
  uint8_t m = (uint8_t)(1u << bit);
  portc_external = lvl ? (uint8_t)(portc_external | m) : (uint8_t)(portc_external & ~m);
  set_external();
  avr_raise_irq(pin_irq[bit], lvl);
}

static void drive_pin_b(int i, int lvl) {  // channel B of encoder i, PB<2+i>
  uint8_t m = (uint8_t)(1u << (ENC_B_BIT0 + i));
  portb_external = lvl ? (uint8_t)(portb_external | m) : (uint8_t)(portb_external & ~m);
  set_external();
  avr_raise_irq(pin_b_irq[i], lvl);
}

// Encoder position in slot pitches at joint angle theta (motor angle = ratio * theta).
static double slot_phase(double theta_joint) { return theta_joint * ratio * slots / (2.0 * M_PI); }

static void update_pins(double frac) {
  for (int i = 0; i < N_MOTORS; ++i) {
    double th = theta_start[i] + (theta_end[i] - theta_start[i]) * frac;
    double phase = slot_phase(th);
    int l = enc_level_a(phase);
    if (l != level[i]) { level[i] = l; drive_pin(i, l); }
    int lb = enc_level_b(phase);
    if (lb != level_b[i]) { level_b[i] = lb; drive_pin_b(i, lb); }
    int h = th <= home_angle[i];
    if (h != home[i]) { home[i] = h; drive_pin(3 + i, h); }
  }
}

// The cycle after `when` at which the next encoder pin of any motor switches within this
// slice (a quarter-pitch boundary, the joint angle linear in time), or 0 if none does.
static avr_cycle_count_t next_edge_cycle(avr_cycle_count_t when) {
  avr_cycle_count_t best = 0;
  double frac = (double)(when - slice_start) / (double)slice_cycles;
  if (frac >= 1.0) return 0;
  for (int i = 0; i < N_MOTORS; ++i) {
    double q0 = 4.0 * slot_phase(theta_start[i]);
    double dq = 4.0 * slot_phase(theta_end[i]) - q0;
    if (dq == 0.0) continue;
    double q = q0 + dq * frac;
    double target = dq > 0 ? floor(q) + 1.0 : ceil(q) - 1.0;
    double f = (target - q0) / dq;
    if (!(f <= 1.0)) continue;
    avr_cycle_count_t c = slice_start + (avr_cycle_count_t)ceil(f * (double)slice_cycles);
    if (c <= when) c = when + 1;
    if (!best || c < best) best = c;
  }
  return best;
}

static void feed_uart(void) {
  while (in_len && !uart_xoff) {
    avr_raise_irq(uart_in, inq[in_head]);
    in_head = (in_head + 1) & (sizeof inq - 1);
    --in_len;
  }
}

static avr_cycle_count_t sub_timer(avr_t* a, avr_cycle_count_t when, void* param) {
  (void)a; (void)param;
  double frac = (double)(when - slice_start) / (double)slice_cycles;
  if (frac > 1.0) frac = 1.0;
  update_pins(frac);
  if (when >= next_feed) {
    feed_uart();
    next_feed = when + sub_cycles;
  }
  avr_cycle_count_t next = next_feed;
  avr_cycle_count_t edge = next_edge_cycle(when);
  if (edge && edge < next) next = edge;
  return next;
}

// (Re)arms the pin timer at the start of a slice: avr_reset() drops every cycle timer, and
// a timer left from the previous slice would miss the first edges of this one.
static void arm_pins(void) {
  avr_cycle_timer_cancel(avr, sub_timer, NULL);
  next_feed = avr->cycle + sub_cycles;
  avr_cycle_count_t edge = next_edge_cycle(avr->cycle);
  avr_cycle_count_t first = edge && edge < next_feed ? edge : next_feed;
  avr_cycle_timer_register(avr, first - avr->cycle, sub_timer, NULL);
}

static void uart_out_cb(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)param;
  if (out_len < sizeof outq) outq[out_len++] = (uint8_t)value;
}
static void uart_xon_cb(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)value; (void)param; uart_xoff = 0;
}
static void uart_xoff_cb(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)value; (void)param; uart_xoff = 1;
}

static int read_all(void* buf, size_t n) {
  uint8_t* p = buf;
  while (n) {
    ssize_t k = read(0, p, n);
    if (k <= 0) return 0;
    p += k; n -= (size_t)k;
  }
  return 1;
}

static int write_all(const void* buf, size_t n) {
  const uint8_t* p = buf;
  while (n) {
    ssize_t k = write(1, p, n);
    if (k <= 0) return 0;
    p += k; n -= (size_t)k;
  }
  return 1;
}

static void log_to_stderr(avr_t* a, const int lvl, const char* format, va_list ap) {
  (void)a;
  if (lvl <= LOG_WARNING) vfprintf(stderr, format, ap);
}

static int parse3(const char* s, double out[3]) {
  return sscanf(s, "%lf,%lf,%lf", &out[0], &out[1], &out[2]) == 3;
}

static void usage(void) {
  fprintf(stderr, "usage: falcon_cosim FIRMWARE.elf [--slots N] [--ratio R] "
                  "[--home-angle A,B,C] [--theta0 A,B,C] [--sub-cycles N]\n");
  exit(2);
}

int main(int argc, char** argv) {
  if (argc < 2) usage();
  double theta0[3] = {0, 0, 0};
  for (int k = 2; k < argc; k += 2) {
    if (k + 1 >= argc) usage();
    const char *a = argv[k], *v = argv[k + 1];
    if (!strcmp(a, "--slots")) slots = atof(v);
    else if (!strcmp(a, "--ratio")) ratio = atof(v);
    else if (!strcmp(a, "--home-angle")) { if (!parse3(v, home_angle)) usage(); }
    else if (!strcmp(a, "--theta0")) { if (!parse3(v, theta0)) usage(); }
    else if (!strcmp(a, "--sub-cycles")) sub_cycles = (avr_cycle_count_t)atol(v);
    else usage();
  }
  if (!(slots > 0 && ratio > 0 && sub_cycles > 0)) {
    fprintf(stderr, "falcon_cosim: slots, ratio and sub-cycles must be positive\n");
    return 2;
  }
  avr_global_logger_set(log_to_stderr);
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(argv[1], &fw) != 0) {
    fprintf(stderr, "falcon_cosim: cannot read firmware %s\n", argv[1]);
    return 1;
  }
  avr = avr_make_mcu_by_name("atmega328p");
  if (!avr) { fprintf(stderr, "falcon_cosim: no atmega328p core in simavr\n"); return 1; }
  avr_init(avr);
  avr->log = LOG_WARNING;
  fw.frequency = F_CPU;
  avr_load_firmware(avr, &fw);
  avr->frequency = F_CPU;

  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          uart_out_cb, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                          uart_xon_cb, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                          uart_xoff_cb, NULL);
  for (int b = 0; b < 2 * N_MOTORS; ++b)
    pin_irq[b] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(ENC_A_PORT), b);
  for (int i = 0; i < N_MOTORS; ++i)
    pin_b_irq[i] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(ENC_B_PORT), ENC_B_BIT0 + i);
  for (int i = 0; i < N_MOTORS; ++i) {
    theta_start[i] = theta_end[i] = theta0[i];
    level[i] = enc_level_a(slot_phase(theta0[i]));
    level_b[i] = enc_level_b(slot_phase(theta0[i]));
    home[i] = theta0[i] <= home_angle[i];
    drive_pin(i, level[i]);
    drive_pin_b(i, level_b[i]);
    drive_pin(3 + i, home[i]);
  }
  arm_pins();

  int stopped = 0;
  for (;;) {
    uint8_t type;
    uint32_t cycles, n;
    double th[3];
    if (!read_all(&type, 1) || !read_all(&cycles, 4) || !read_all(th, sizeof th) ||
        !read_all(&n, 4))
      break;  // the plant is gone
    while (n) {  // into the receive queue (wrapping ring buffer)
      uint8_t chunk[4096];
      uint32_t m = n < sizeof chunk ? n : (uint32_t)sizeof chunk;
      if (!read_all(chunk, m)) return 0;
      for (uint32_t k = 0; k < m && in_len < sizeof inq; ++k) {
        inq[(in_head + in_len) & (sizeof inq - 1)] = chunk[k];
        ++in_len;
      }
      n -= m;
    }
    if (type == 3) break;
    if (type == 2) {  // MCU reset, as the Uno's auto-reset on port open; the plant stays
      avr_reset(avr);
      uart_xoff = 0;
      in_len = 0;
      set_external();
      for (int i = 0; i < N_MOTORS; ++i) {
        avr_raise_irq(pin_irq[i], level[i]);
        avr_raise_irq(pin_b_irq[i], level_b[i]);
        avr_raise_irq(pin_irq[3 + i], home[i]);
      }
      cycles = 0;
    }
    for (int i = 0; i < N_MOTORS; ++i) {
      theta_start[i] = theta_end[i];
      theta_end[i] = type == 1 ? th[i] : theta_end[i];
    }
    slice_start = avr->cycle;
    slice_cycles = cycles ? cycles : 1;
    avr_cycle_count_t target = avr->cycle + cycles;
    feed_uart();
    arm_pins();
    while (!stopped && avr->cycle < target) {
      int st = avr_run(avr);
      if (st == cpu_Done || st == cpu_Crashed) {
        fprintf(stderr, "falcon_cosim: firmware stopped (state %d) at cycle %llu\n", st,
                (unsigned long long)avr->cycle);
        stopped = 1;
      }
    }
    update_pins(1.0);
    uint64_t cyc = avr->cycle;
    double duty[3];
    for (int i = 0; i < N_MOTORS; ++i) duty[i] = read_duty(avr->data, i);
    uint32_t status = stopped ? 1u : 0u;
    uint32_t nout = (uint32_t)out_len;
    if (!write_all(&cyc, 8) || !write_all(duty, sizeof duty) || !write_all(&status, 4) ||
        !write_all(&nout, 4) || !write_all(outq, out_len))
      break;
    out_len = 0;
  }
  return 0;
}
