// The firmware's core (controller, PID, direction latch, velocity estimate) compiled natively
// on the fake HAL, driven by a text script on stdin: the reference side of the Python/C++
// parity test of the board's velocity loop (tests/test_plant_board.py against
// falcon_twin/plant/board.py). Commands go in as real protocol frames, so the core runs
// exactly the code the Uno runs (the same C++; the AVR's float routines are not checked here).
//
// One command per line, times in microseconds (< 2^32), floats in C hex (%a) or decimal:
//   B t c0 c1 c2              counts at reset, then Controller::begin(t, 0)
//   M t mode                  SET_MODE
//   V t s0 s1 s2              SET_VELOCITY, counts/s
//   P t p0 p1 p2              SET_PWM
//   G t mask kp ki kd kff     SET_GAINS
//   C t watchdog_ms telemetry_units rest_ms   SET_CONFIG
//   T t c0 c1 c2              the encoder counters become c, then Controller::poll(t)
// Output, one line per command:
//   commands:  A result       the ACK result the board sent for it (0 when it sent none: OK)
//   T:         T t mode out0 out1 out2 dir0 dir1 dir2 hold_mask v0 v1 v2 i0 i1 i2
//              (out: the pwm given to hal_motor, dir: the counting direction, v: the velocity
//              estimate in counts/s, i: the PID integral in pwm; v and i in %a, exact)
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <vector>

#include "core/controller.h"
#include "core/protocol.h"
#include "fake_hal.h"

namespace {

struct Acks {
  uint8_t seq;
  int result;
  static void cb(const proto::Frame& f, void* ctx) {
    Acks* a = static_cast<Acks*>(ctx);
    if (f.type == PROTO_MSG_ACK && f.payload[0] == a->seq) a->result = f.payload[2];
  }
};

// The ACK result for frame `seq` among the bytes the board sent (0 when none); clears TX.
int ack_result(uint8_t seq) {
  Acks a{seq, 0};
  proto::Parser p(&Acks::cb, &a);
  for (uint8_t b : board.tx) p.feed(b, 0);
  board.tx.clear();
  return a.result;
}

float arg_f(char** s) { return strtof(*s, s); }
long arg_i(char** s) { return strtol(*s, s, 0); }

}  // namespace

int main() {
  Controller ctrl;
  uint8_t seq = 0;
  char line[512];
  while (fgets(line, sizeof line, stdin)) {
    char* s = line + 1;
    char op = line[0];
    if (op == '\n' || op == '#' || op == 0) continue;
    uint32_t t = (uint32_t)strtoul(s, &s, 0);
    uint8_t p[PROTO_MAX_PAYLOAD];
    uint8_t type = 0, len = 0;
    switch (op) {
      case 'B':
        for (int i = 0; i < 3; ++i) board.counts[i] = (int32_t)arg_i(&s);
        ctrl.begin(t, 0);
        board.tx.clear();
        printf("A 0\n");
        continue;
      case 'T': {
        for (int i = 0; i < 3; ++i) board.counts[i] = (int32_t)arg_i(&s);
        ctrl.poll(t);
        board.tx.clear();
        unsigned hold = (ctrl.status() >> 8) & 0x7;
        printf("T %u %u %d %d %d %d %d %d %u", t, ctrl.mode(), board.pwm[0], board.pwm[1],
               board.pwm[2], board.dir[0], board.dir[1], board.dir[2], hold);
        for (int i = 0; i < 3; ++i) printf(" %a", (double)ctrl.velocity(i));
        for (int i = 0; i < 3; ++i) printf(" %a", (double)ctrl.integral(i));
        printf("\n");
        continue;
      }
      case 'M':
        type = PROTO_MSG_SET_MODE; len = PROTO_LEN_SET_MODE;
        p[0] = (uint8_t)arg_i(&s);
        break;
      case 'V':
        type = PROTO_MSG_SET_VELOCITY; len = PROTO_LEN_SET_VELOCITY;
        for (int i = 0; i < 3; ++i) proto::put_f32(p + 4 * i, arg_f(&s));
        break;
      case 'P':
        type = PROTO_MSG_SET_PWM; len = PROTO_LEN_SET_PWM;
        for (int i = 0; i < 3; ++i) proto::put_u16(p + 2 * i, (uint16_t)(int16_t)arg_i(&s));
        break;
      case 'G':
        type = PROTO_MSG_SET_GAINS; len = PROTO_LEN_SET_GAINS;
        p[0] = (uint8_t)arg_i(&s);
        for (int k = 0; k < 4; ++k) proto::put_f32(p + 1 + 4 * k, arg_f(&s));
        break;
      case 'C':
        type = PROTO_MSG_SET_CONFIG; len = PROTO_LEN_SET_CONFIG;
        memset(p, 0, sizeof p);
        for (int k = 0; k < 3; ++k) proto::put_u16(p + 2 * k, (uint16_t)arg_i(&s));
        break;
      default:
        fprintf(stderr, "board_loop: unknown command %c\n", op);
        return 2;
    }
    uint8_t buf[PROTO_OVERHEAD + PROTO_MAX_PAYLOAD];
    size_t n = proto::encode_frame(buf, type, seq, p, len);
    for (size_t k = 0; k < n; ++k) ctrl.on_byte(buf[k], t);
    printf("A %d\n", ack_result(seq));
    ++seq;
  }
  return 0;
}
