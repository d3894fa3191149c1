// falcon_sim: the emulated board. Runs the firmware ELF in simavr (ATmega328P, 16 MHz),
// bridges its UART to a pseudo-terminal and emulates the plant: it reads the PWM duty and
// direction pins of the three motors, integrates a DC motor model per motor and drives the
// encoder (channels A and B) and homing-sensor input pins.
//
//   falcon_sim FIRMWARE.elf [--link PATH] [--speed 1.0] [--host-lead S] [plant options...]
//
// --host-lead S (s, 0 = off, at most 0.1): the board waits for a PC that fell behind in reading.
// Emulated time (firmware and plant) stands still while a byte the board sent has waited
// unread for more than S of emulated time (the pty's input queue, FIONREAD on its slave), and
// goes on at --speed once the PC has read it. A PC descheduled by a loaded machine then cannot
// trip the board's link watchdog; a PC that keeps reading sees the board exactly as without it.
// It waits only while the line is up, a program has the port open (inotify on the slave:
// opens less closes) and that program's own writes do not fill the input buffer (it is then
// blocked writing, not stalled), so a closed port or a cut cable leave it at real time.
// A PC that stops reading on purpose (to test the watchdog) needs it off.
//
// It prints "PTY /dev/pts/N" on stdout, then answers line commands on stdin, one JSON line
// each on stdout:  state | link 0|1 | reset | load T1,T2,T3 | quit
// Times in its answers are emulated (firmware) seconds: cycles / 16 MHz.
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <sys/inotify.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_cycle_timers.h>
#include <sim_interrupts.h>

#include "board_pins.h"
#include "motor_model.h"

typedef struct {
  // parameters (motor shaft unless said otherwise)
  double supply, kt, R, imax, J, damping, coulomb, slots, ratio, home_angle;
  // state
  double theta_m, omega_m;  // rad, rad/s at the motor shaft
  int level;                // encoder channel A pin level
  int level_b;              // encoder channel B pin level (a quarter slot pitch later)
  int home;                 // homing sensor pin level
  long long edges;          // signed rising edges of A: +1 moving forward, -1 backward
  long long rising;         // all rising edges of A
  long long edges_at_home;  // edges when the sensor last became active
  long long a_edges;        // signed edges of A, both ways (what x2 decoding counts)
  long long a_edges_at_home;
  double duty;              // signed applied duty, -1..1
  double load;              // external torque at the joint, N m (gravity, a hand)
} motor_t;

static avr_t* avr;
static motor_t motor[N_MOTORS];
static avr_irq_t* uart_in;
static int uart_xoff;
static int pty_master = -1, pty_slave = -1;
static int link_up = 1;
static int reset_on_open = 0;  // emulate the Uno's auto-reset when a program opens the port
static int client = 1;         // with reset_on_open: someone has the pty slave open
static int open_watch = -1;    // inotify on the slave: every open() of the port
static uint8_t inbuf[4096];
static size_t in_len;
static uint8_t outbuf[1 << 16];  // what the pty cannot take yet (the PC reads late)
static size_t out_len;
static unsigned long long rx_bytes, tx_bytes, dropped_out;
static double rx_last_t = -1, pwm_zero_t = -1, pwm_nonzero_t = -1;
static int resets;
static double plant_dt = 4e-6;
// --host-lead: (bytes the board had sent in all, emulated time) at the end of each slice that
// sent some, oldest first, for the bytes the PC may not have read yet
static double host_lead = 0.0;
static unsigned long long emitted;  // bytes the board sent towards the pty (link up)
#define EMIT_RING 4096
static struct { unsigned long long upto; double t; } emit_ring[EMIT_RING];
static size_t emit_head, emit_n;
static unsigned long long emit_recorded;
static unsigned long long host_waits;  // times the board waited for the PC to read
static int host_watch = -1;            // inotify on the pty's slave: opens and closes
static int host_opens;                 // programs that have the port open now
static int host_waiting;               // the board is waiting for the PC now
static double host_wait_s;             // wall seconds it waited, in all
static avr_cycle_count_t plant_cycles;
static avr_irq_t* enc_irq[N_MOTORS];
static avr_irq_t* enc_b_irq[N_MOTORS];
static avr_irq_t* home_irq[N_MOTORS];
static uint8_t portc_external, portb_external;
// the encoder interrupt (PCINT1, vector 4) as the emulated core runs it
#define PCINT1_VECTOR 4
static avr_cycle_count_t isr_start;
static unsigned long long isr_n, isr_cycles, isr_max;

static double emu_time(void) { return (double)avr->cycle / (double)F_CPU; }

static void set_external(void) {
  // Keep simavr's notion of the externally driven port levels (PC0-PC5, PB2-PB4) in sync
  // with the pins we drive, so its pull-up handling never overwrites them.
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

// Drives bit `bit` of port C ('C') or B ('B') through its ioport irq.
static void drive_pin_on(char port, int bit, avr_irq_t* irq, int level) {
  uint8_t m = (uint8_t)(1u << bit);
  uint8_t* ext = port == ENC_B_PORT ? &portb_external : &portc_external;
  *ext = level ? (uint8_t)(*ext | m) : (uint8_t)(*ext & ~m);
  set_external();
  avr_raise_irq(irq, level);
}

static void drive_pin(int bit, avr_irq_t* irq, int level) { drive_pin_on('C', bit, irq, level); }

static void isr_running_cb(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)param;
  if (value) {
    isr_start = avr->cycle;
  } else if (isr_start) {
    unsigned long long c = avr->cycle - isr_start;
    ++isr_n;
    isr_cycles += c;
    if (c > isr_max) isr_max = c;
    isr_start = 0;
  }
}

// UART bridge: no polling sleep (it throttles the core at high baud), no console echo.
static void set_uart_flags(void) {
  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
}

static void plant_step(double dt) {
  int any = 0;
  for (int i = 0; i < N_MOTORS; ++i) {
    motor_t* m = &motor[i];
    m->duty = read_duty(avr->data, i);
    if (m->duty != 0.0) any = 1;
    // the motor (motor_model.h), with the external load at the joint reflected through the
    // cable (tau_m = tau_j / ratio)
    motor_model_t p = {m->supply, m->kt, m->R, m->imax, m->J, m->damping, m->coulomb};
    double w_mid =
        motor_model_step(&p, m->duty, m->load / m->ratio, &m->theta_m, &m->omega_m, dt);
    // Encoder: slots per motor turn; channel A high over the first half of each slot,
    // channel B a quarter slot later (board_pins.h).
    double phase = m->theta_m * m->slots / (2.0 * M_PI);
    if (motor_encoder_a(phase, w_mid, &m->level, &m->edges, &m->rising, &m->a_edges))
      drive_pin(i, enc_irq[i], m->level);
    int level_b = enc_level_b(phase);
    if (level_b != m->level_b) {
      m->level_b = level_b;
      drive_pin_on(ENC_B_PORT, ENC_B_BIT0 + i, enc_b_irq[i], level_b);
    }
    int home = (m->theta_m / m->ratio) <= m->home_angle;
    if (home != m->home) {
      m->home = home;
      if (home) {
        m->edges_at_home = m->edges;
        m->a_edges_at_home = m->a_edges;
      }
      drive_pin(3 + i, home_irq[i], home);
    }
  }
  double t = emu_time();
  if (any) {
    if (pwm_nonzero_t < 0 || pwm_zero_t >= 0) pwm_nonzero_t = t;
    pwm_zero_t = -1;
  } else if (pwm_zero_t < 0) {
    pwm_zero_t = t;
  }
}

static avr_cycle_count_t last_plant_cycle;

static avr_cycle_count_t plant_timer(avr_t* a, avr_cycle_count_t when, void* param) {
  (void)a; (void)param;
  plant_step(plant_dt);
  last_plant_cycle = when;
  return when + plant_cycles;
}

// After any MCU reset (ours, or the AVR hardware watchdog's): avr_reset() clears every cycle
// timer and the port state, so register the plant again and drive the input pins again.
static void after_reset(void) {
  avr_cycle_timer_register(avr, plant_cycles, plant_timer, NULL);
  last_plant_cycle = avr->cycle;
  set_uart_flags();
  uart_xoff = 0;
  set_external();
  for (int i = 0; i < N_MOTORS; ++i) {
    avr_raise_irq(enc_irq[i], motor[i].level);
    avr_raise_irq(enc_b_irq[i], motor[i].level_b);
    avr_raise_irq(home_irq[i], motor[i].home);
  }
  isr_start = 0;
  ++resets;
}

static void uart_out_cb(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)param;
  ++tx_bytes;
  if (!link_up) { ++dropped_out; return; }
  if (out_len < sizeof outbuf) {
    outbuf[out_len++] = (uint8_t)value;
    ++emitted;
  } else {
    ++dropped_out;
  }
}
static void uart_xon_cb(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)value; (void)param; uart_xoff = 0;
}
static void uart_xoff_cb(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)value; (void)param; uart_xoff = 1;
}

static void feed_uart(void) {
  size_t k = 0;
  while (k < in_len && !uart_xoff) {
    avr_raise_irq(uart_in, inbuf[k++]);
    ++rx_bytes;
    rx_last_t = emu_time();
  }
  memmove(inbuf, inbuf + k, in_len - k);
  in_len -= k;
}

// --host-lead: bytes waiting in the pty's slave input queue, unread by the PC. The kernel
// moves what the master writes into that queue later, from a worker thread, which a loaded
// machine can delay by 100 ms; FIONREAD does not count them meanwhile. A poll of the slave
// first waits for that move when the queue is empty (n_tty_poll flushes the pending work), and
// pump_pty writes only into an empty queue, so nothing is ever in flight uncounted.
static int host_paced(void) { return host_lead > 0 && link_up && host_opens > 0; }
static int slave_unread(void) {
  int queued = 0;
  if (pty_slave < 0) return 0;
  struct pollfd sp = {pty_slave, POLLIN, 0};
  poll(&sp, 1, 0);
  if (ioctl(pty_slave, FIONREAD, &queued) != 0 || queued < 0) queued = 0;
  return queued;
}

static void pump_pty(void) {
  if (in_len < sizeof inbuf) {
    ssize_t n = read(pty_master, inbuf + in_len, sizeof inbuf - in_len);
    if (n > 0) {
      if (link_up) in_len += (size_t)n;  // a cut link loses what the PC sends
    }
  }
  if (out_len && !(host_paced() && slave_unread() > 0)) {
    ssize_t n = write(pty_master, outbuf, out_len);
    if (n > 0) {
      memmove(outbuf, outbuf + n, out_len - (size_t)n);
      out_len -= (size_t)n;
    } else if (n < 0 && errno != EAGAIN) {
      out_len = 0;
    }
  }
}

// --host-lead: note the bytes the board sent during the slice just run.
static void record_emitted(void) {
  if (host_lead <= 0 || emitted == emit_recorded) return;
  emit_recorded = emitted;
  double t = (double)avr->cycle / (double)F_CPU;
  if (emit_n == EMIT_RING) {  // full (cannot happen with a lead under 0.4 s): merge the newest
    emit_ring[(emit_head + emit_n - 1) % EMIT_RING].upto = emitted;
    return;
  }
  size_t k = (emit_head + emit_n++) % EMIT_RING;
  emit_ring[k].upto = emitted;
  emit_ring[k].t = t;
}

// --host-lead: follow the opens and closes of the port by other programs.
static void count_port_users(void) {
  char buf[4096] __attribute__((aligned(__alignof__(struct inotify_event))));
  ssize_t n;
  while ((n = read(host_watch, buf, sizeof buf)) > 0) {
    for (char* q = buf; q < buf + n;) {
      struct inotify_event* ev = (struct inotify_event*)q;
      if (ev->mask & IN_OPEN) ++host_opens;
      if (ev->mask & (IN_CLOSE_WRITE | IN_CLOSE_NOWRITE)) --host_opens;
      q += sizeof *ev + ev->len;
    }
  }
  if (host_opens < 0) host_opens = 0;
}

// Emulated time at which the oldest byte the PC has not read yet was sent, or -1 when it has
// read everything. Unread: what the pty could not take yet, plus the slave's input queue
// (slave_unread: exact).
static double oldest_unread_t(void) {
  unsigned long long pending = out_len + (unsigned long long)slave_unread();
  if (pending == 0 || pending > emitted) {
    emit_n = 0;
    return -1.0;
  }
  unsigned long long oldest = emitted - pending + 1;  // its number, counted from 1
  while (emit_n && emit_ring[emit_head].upto < oldest) {
    emit_head = (emit_head + 1) % EMIT_RING;
    --emit_n;
  }
  return emit_n ? emit_ring[emit_head].t : emu_time();
}

static void print_state(void) {
  printf("{\"t\": %.9f, \"cycle\": %llu, \"link\": %d, \"resets\": %d, \"rx_bytes\": %llu, "
         "\"tx_bytes\": %llu, \"rx_last_t\": %.9f, \"pwm_zero_t\": %.9f, "
         "\"pwm_nonzero_t\": %.9f, \"isr_n\": %llu, \"isr_cycles\": %llu, "
         "\"isr_max\": %llu, \"host_lead\": %.9g, \"host_waits\": %llu, "
         "\"host_wait_s\": %.6f, \"waiting\": %d, \"motors\": [",
         emu_time(), (unsigned long long)avr->cycle, link_up, resets, rx_bytes, tx_bytes,
         rx_last_t, pwm_zero_t, pwm_nonzero_t, isr_n, isr_cycles, isr_max, host_lead,
         host_waits, host_wait_s, host_waiting);
  for (int i = 0; i < N_MOTORS; ++i) {
    motor_t* m = &motor[i];
    printf("%s{\"theta\": %.9g, \"omega\": %.9g, \"edges\": %lld, \"rising\": %lld, "
           "\"edges_at_home\": %lld, \"a_edges\": %lld, \"a_edges_at_home\": %lld, "
           "\"duty\": %.9g, \"home\": %d, \"load\": %.9g}",
           i ? ", " : "", m->theta_m / m->ratio, m->omega_m / m->ratio, m->edges, m->rising,
           m->edges_at_home, m->a_edges, m->a_edges_at_home, m->duty, m->home, m->load);
  }
  printf("]}\n");
  fflush(stdout);
}

static int handle_command(char* line) {
  char* nl = strchr(line, '\n');
  if (nl) *nl = 0;
  if (!strcmp(line, "state")) {
    print_state();
  } else if (!strncmp(line, "link ", 5)) {
    link_up = atoi(line + 5) != 0;
    in_len = 0;
    out_len = 0;
    printf("{\"ok\": true, \"link\": %d, \"t\": %.9f}\n", link_up, emu_time());
    fflush(stdout);
  } else if (!strcmp(line, "reset")) {
    // What the Uno's auto-reset does when the port opens: the MCU restarts, the plant stays.
    avr_reset(avr);
    after_reset();
    in_len = 0;
    out_len = 0;
    printf("{\"ok\": true, \"reset\": %d, \"t\": %.9f}\n", resets, emu_time());
    fflush(stdout);
  } else if (!strncmp(line, "load ", 5)) {
    // an external torque at each joint (N m, + toward larger angles), until changed
    double t[3];
    if (sscanf(line + 5, "%lf,%lf,%lf", &t[0], &t[1], &t[2]) != 3 || !isfinite(t[0]) ||
        !isfinite(t[1]) || !isfinite(t[2])) {
      printf("{\"ok\": false, \"error\": \"load needs three finite joint torques in N m\"}\n");
    } else {
      for (int i = 0; i < N_MOTORS; ++i) motor[i].load = t[i];
      printf("{\"ok\": true, \"load\": [%.9g, %.9g, %.9g], \"t\": %.9f}\n", t[0], t[1], t[2],
             emu_time());
    }
    fflush(stdout);
  } else if (!strcmp(line, "quit")) {
    printf("{\"ok\": true, \"quit\": true}\n");
    fflush(stdout);
    return 0;
  } else if (line[0]) {
    printf("{\"ok\": false, \"error\": \"unknown command: %s\"}\n", line);
    fflush(stdout);
  }
  return 1;
}

static int parse3(const char* s, double out[3]) {
  return sscanf(s, "%lf,%lf,%lf", &out[0], &out[1], &out[2]) == 3;
}

static double wall_time(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

// simavr logs to stdout by default; stdout is our control channel, so send logs to stderr.
static void log_to_stderr(avr_t* a, const int level, const char* format, va_list ap) {
  (void)a;
  if (level <= LOG_WARNING) vfprintf(stderr, format, ap);
}

static void usage(void) {
  fprintf(stderr,
          "usage: falcon_sim FIRMWARE.elf [--link PATH] [--speed X (1 = real time, 0 = free)]\n"
          "  [--host-lead S (0 = off, at most 0.1)]\n"
          "  [--supply V] [--kt NM_PER_A] [--R OHM] [--imax A] [--J KGM2] [--damping NMS]\n"
          "  [--coulomb NM] [--slots N] [--ratio R] [--home-angle RAD] [--theta0 A,B,C]\n"
          "  [--plant-dt S] [--reset-on-open 0|1]\n");
  exit(2);
}

int main(int argc, char** argv) {
  if (argc < 2) usage();
  const char* elf = argv[1];
  const char* link_path = NULL;
  double speed = 1.0;
  double theta0[3] = {0.3, 0.2, 0.4};
  motor_t proto;
  memset(&proto, 0, sizeof proto);
  proto.supply = 30.0; proto.kt = 0.030; proto.R = 8.0; proto.imax = 2.0; proto.J = 5e-6;
  proto.damping = 2e-6; proto.coulomb = 1e-3; proto.slots = 320; proto.ratio = 110.0 / 14.25;
  for (int k = 2; k < argc; ++k) {
    const char* a = argv[k];
    if (k + 1 >= argc) usage();
    const char* v = argv[++k];
    if (!strcmp(a, "--link")) link_path = v;
    else if (!strcmp(a, "--speed")) speed = atof(v);
    else if (!strcmp(a, "--host-lead")) host_lead = atof(v);
    else if (!strcmp(a, "--supply")) proto.supply = atof(v);
    else if (!strcmp(a, "--kt")) proto.kt = atof(v);
    else if (!strcmp(a, "--R")) proto.R = atof(v);
    else if (!strcmp(a, "--imax")) proto.imax = atof(v);
    else if (!strcmp(a, "--J")) proto.J = atof(v);
    else if (!strcmp(a, "--damping")) proto.damping = atof(v);
    else if (!strcmp(a, "--coulomb")) proto.coulomb = atof(v);
    else if (!strcmp(a, "--slots")) proto.slots = atof(v);
    else if (!strcmp(a, "--ratio")) proto.ratio = atof(v);
    else if (!strcmp(a, "--home-angle")) proto.home_angle = atof(v);
    else if (!strcmp(a, "--plant-dt")) plant_dt = atof(v);
    else if (!strcmp(a, "--reset-on-open")) reset_on_open = atoi(v) != 0;
    else if (!strcmp(a, "--theta0")) { if (!parse3(v, theta0)) usage(); }
    else usage();
  }
  if (!(proto.J > 0 && proto.R > 0 && proto.slots > 0 && proto.ratio > 0 && plant_dt > 0)) {
    fprintf(stderr, "falcon_sim: J, R, slots, ratio and plant-dt must be positive\n");
    return 2;
  }
  if (!(host_lead >= 0 && host_lead <= 0.1)) {
    fprintf(stderr, "falcon_sim: --host-lead must be within 0..0.1 s\n");
    return 2;
  }
  if (host_lead > 0 && reset_on_open) {
    // it reads the PC's backlog on the pty's slave, which --reset-on-open must leave closed
    fprintf(stderr, "falcon_sim: --host-lead needs --reset-on-open 0\n");
    return 2;
  }

  avr_global_logger_set(log_to_stderr);
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(elf, &fw) != 0) {
    fprintf(stderr, "falcon_sim: cannot read firmware %s\n", elf);
    return 1;
  }
  avr = avr_make_mcu_by_name("atmega328p");
  if (!avr) { fprintf(stderr, "falcon_sim: no atmega328p core in simavr\n"); return 1; }
  avr_init(avr);
  avr->log = LOG_WARNING;
  fw.frequency = F_CPU;
  avr_load_firmware(avr, &fw);
  avr->frequency = F_CPU;

  set_uart_flags();
  uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          uart_out_cb, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                          uart_xon_cb, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                          uart_xoff_cb, NULL);

  // Plant: encoder channel A on PC0-PC2 (A0-A2), channel B on PB2-PB4 (D10-D12), homing
  // sensors on PC3-PC5 (A3-A5).
  for (int i = 0; i < N_MOTORS; ++i) {
    motor[i] = proto;
    motor[i].theta_m = theta0[i] * proto.ratio;
    enc_irq[i] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(ENC_A_PORT), i);
    enc_b_irq[i] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(ENC_B_PORT), ENC_B_BIT0 + i);
    home_irq[i] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(HOME_PORT), HOME_BIT0 + i);
    double phase = motor[i].theta_m * proto.slots / (2.0 * M_PI);
    motor[i].level = enc_level_a(phase);
    motor[i].level_b = enc_level_b(phase);
    motor[i].home = theta0[i] <= proto.home_angle;
    drive_pin(i, enc_irq[i], motor[i].level);
    drive_pin_on(ENC_B_PORT, ENC_B_BIT0 + i, enc_b_irq[i], motor[i].level_b);
    drive_pin(HOME_BIT0 + i, home_irq[i], motor[i].home);
  }
  avr_irq_t* isr_irq = avr_get_interrupt_irq(avr, PCINT1_VECTOR);
  if (isr_irq) avr_irq_register_notify(isr_irq + AVR_INT_IRQ_RUNNING, isr_running_cb, NULL);
  plant_cycles = (avr_cycle_count_t)(plant_dt * F_CPU + 0.5);
  if (plant_cycles < 1) plant_cycles = 1;
  avr_cycle_timer_register(avr, plant_cycles, plant_timer, NULL);
  last_plant_cycle = avr->cycle;

  // Pseudo-terminal, raw. Normally we keep the slave open so the master never sees a
  // hang-up; with --reset-on-open we close it and watch the master's POLLHUP to see a program
  // open the port, and reset the MCU then, as the Uno's DTR auto-reset does.
  pty_master = posix_openpt(O_RDWR | O_NOCTTY);
  if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master)) {
    perror("falcon_sim: pty");
    return 1;
  }
  const char* slave_name = ptsname(pty_master);
  pty_slave = open(slave_name, O_RDWR | O_NOCTTY);
  struct termios tio;
  tcgetattr(pty_slave, &tio);
  cfmakeraw(&tio);
  tcsetattr(pty_slave, TCSANOW, &tio);
  if (reset_on_open) {
    close(pty_slave);
    pty_slave = -1;
    client = 0;
    open_watch = inotify_init1(IN_NONBLOCK);
    if (open_watch < 0 || inotify_add_watch(open_watch, slave_name, IN_OPEN) < 0) {
      perror("falcon_sim: inotify on the pty");
      return 1;
    }
  }
  if (host_lead > 0) {  // after our own open of the slave, which it must not count
    host_watch = inotify_init1(IN_NONBLOCK);
    if (host_watch < 0 ||
        inotify_add_watch(host_watch, slave_name, IN_OPEN | IN_CLOSE_WRITE | IN_CLOSE_NOWRITE) < 0) {
      perror("falcon_sim: inotify on the pty");
      return 1;
    }
  }
  fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
  if (link_path) {
    unlink(link_path);
    if (symlink(slave_name, link_path) != 0) perror("falcon_sim: symlink");
  }
  signal(SIGPIPE, SIG_IGN);
  printf("PTY %s\n", slave_name);
  fflush(stdout);

  const avr_cycle_count_t chunk = F_CPU / 10000;  // 100 us of emulated time per slice
  double wall0 = wall_time();
  double emu0 = emu_time();
  char line[256];
  size_t line_len = 0;
  int running = 1;
  double wait_start = 0.0;
  while (running) {
    if (host_lead > 0) {
      count_port_users();
      double since = host_paced() ? oldest_unread_t() : -1.0;
      // a PC whose writes fill our input buffer is blocked writing, not stalled: waiting for
      // it to read would deadlock both
      int behind = since >= 0 && emu_time() - since > host_lead && in_len < sizeof inbuf;
      if (behind && !host_waiting) {
        host_waiting = 1;
        ++host_waits;
        wait_start = wall_time();
      } else if (!behind && host_waiting) {
        host_waiting = 0;
        host_wait_s += wall_time() - wait_start;
        wall0 = wall_time();  // go on at --speed from here, no catching up
        emu0 = emu_time();
      }
    }
    avr_cycle_count_t target = host_waiting ? avr->cycle : avr->cycle + chunk;
    while (avr->cycle < target) {
      int st = avr_run(avr);
      if (st == cpu_Done || st == cpu_Crashed) {
        fprintf(stderr, "falcon_sim: firmware stopped (state %d) at t = %.6f s\n", st,
                emu_time());
        printf("{\"ok\": false, \"error\": \"firmware stopped\"}\n");
        fflush(stdout);
        running = 0;
        break;
      }
    }
    // the plant timer is gone after a reset the firmware caused (hardware watchdog)
    if (avr->cycle - last_plant_cycle > 4 * plant_cycles + chunk) after_reset();
    if (reset_on_open) {
      char ev[256];
      int opened = 0;
      while (read(open_watch, ev, sizeof ev) > 0) opened = 1;
      if (opened) {  // the port was opened: the Uno resets (DTR)
        avr_reset(avr);
        after_reset();
        in_len = 0;
        out_len = 0;
      }
      struct pollfd hp = {pty_master, 0, 0};
      poll(&hp, 1, 0);
      client = opened || !(hp.revents & POLLHUP);
    }
    if (client) {
      pump_pty();
    } else {
      out_len = 0;  // nobody listens: what the board sends is lost, as on a closed port
    }
    feed_uart();
    record_emitted();

    double sleep_s = 0.0;
    if (host_waiting) {
      sleep_s = 250e-6;  // look again at what the PC has read (its reads wake nothing here)
    } else if (speed > 0) {
      double ahead = (emu_time() - emu0) / speed - (wall_time() - wall0);
      // Sleep whenever emulated time is ahead, to the microsecond (ppoll): the board then
      // runs at a steady pace, at most one slice (100 us) ahead of the wall clock. A
      // millisecond sleep let it run up to 2 ms ahead in bursts, so its telemetry came in
      // bursts and the PC's answers landed up to 2 ms late in firmware time.
      if (ahead > 0) sleep_s = ahead;
      // Fell behind (the host was descheduled): re-anchor instead of catching up, so the
      // board never sees a burst of fast emulated time between two of the PC's commands.
      if (ahead < -0.002) { wall0 = wall_time(); emu0 = emu_time(); }
    }
    // Sleep until real time catches up, or until the PC or the test harness sends bytes.
    struct pollfd pfd[2] = {{0, POLLIN, 0}, {pty_master, POLLIN, 0}};
    if (!client && sleep_s > 0.002) sleep_s = 0.002;  // look for a client every 2 ms
    struct timespec ts = {(time_t)sleep_s, (long)((sleep_s - (double)(time_t)sleep_s) * 1e9)};
    // (while waiting, the pty is pumped each pass: polling it could spin on a full inbuf)
    int ready = ppoll(pfd, client && !host_waiting ? 2 : 1, &ts, NULL);
    if (ready > 0 && client && (pfd[1].revents & POLLIN)) {
      pump_pty();  // the PC's bytes go in now, not after the next slice
      feed_uart();
    }
    if (ready > 0 && (pfd[0].revents & (POLLIN | POLLHUP))) {
      ssize_t n = read(0, line + line_len, sizeof line - 1 - line_len);
      if (n <= 0) break;  // stdin closed: the parent is gone
      line_len += (size_t)n;
      line[line_len] = 0;
      char* nl;
      while ((nl = strchr(line, '\n')) != NULL) {
        *nl = 0;
        if (!handle_command(line)) running = 0;
        size_t used = (size_t)(nl - line) + 1;
        memmove(line, nl + 1, line_len - used + 1);
        line_len -= used;
      }
      if (line_len >= sizeof line - 1) line_len = 0;
    }
  }
  if (link_path) unlink(link_path);
  return 0;
}
