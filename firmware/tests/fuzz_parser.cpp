// libFuzzer target (clang -fsanitize=fuzzer,address,undefined): the frame parser and the
// controller behind it, fed arbitrary bytes with arbitrary gaps between them.
//
// Checked on every input: no memory error or UB (sanitizers); every frame the parser
// delivers re-encodes to bytes that occur in the input (nothing is invented); the bounded
// parser (push + run in slices) ends with the same counters and never exceeds its slice;
// the motors never get a duty beyond PROTO_PWM_MAX.
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <algorithm>
#include <vector>

#include "core/controller.h"
#include "core/protocol.h"
#include "fake_hal.h"

namespace {
struct Check {
  const uint8_t* data;
  size_t size;
  static void cb(const proto::Frame& f, void* ctx) {
    Check* c = static_cast<Check*>(ctx);
    if (f.len > PROTO_MAX_PAYLOAD) abort();
    uint8_t enc[PROTO_OVERHEAD + PROTO_MAX_PAYLOAD];
    size_t n = proto::encode_frame(enc, f.type, f.seq, f.payload, f.len);
    if (std::search(c->data, c->data + c->size, enc, enc + n) == c->data + c->size) abort();
  }
};
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // After a byte 0xFE the clock advances by (next byte & 0x0F) * 3 ms, so the inter-byte
  // timeout is exercised too.
  // The bounded path (push + run in slices of a few units) must deliver exactly what the
  // unbounded feed delivers.
  Check check = {data, size};
  proto::Parser parser(&Check::cb, &check);
  Check check2 = {data, size};
  proto::Parser sliced(&Check::cb, &check2);
  uint16_t budget = size ? (uint16_t)(1 + data[0] % 40) : 1;
  uint32_t t = 0;
  for (size_t i = 0; i < size; ++i) {
    if (data[i] == 0xFE && i + 1 < size) t += (uint32_t)(data[i + 1] & 0x0F) * 3000u;
    parser.feed(data[i], t);
    sliced.push(data[i], t);
    while (!sliced.run(budget)) {
      if (sliced.last_run_units() > budget + 18) abort();  // a slice: budget + one step
    }
  }
  parser.poll(t + PROTO_INTERBYTE_TIMEOUT_US + 1);
  sliced.poll(t + PROTO_INTERBYTE_TIMEOUT_US + 1);
  if (!parser.idle() || !sliced.idle()) abort();
  if (memcmp(&parser.counters(), &sliced.counters(), sizeof(proto::ParserCounters)) != 0) abort();

  // The firmware loop's fast path (bulk_need / bulk_done: a frame's body copied in chunks,
  // here of 1..8 bytes from the input) must deliver the same as well, gaps included.
  Check check3 = {data, size};
  proto::Parser bulk(&Check::cb, &check3);
  std::vector<uint32_t> times(size);  // each byte's time, as feed() saw it
  t = 0;
  for (size_t i = 0; i < size; ++i) {
    if (data[i] == 0xFE && i + 1 < size) t += (uint32_t)(data[i + 1] & 0x0F) * 3000u;
    times[i] = t;
  }
  size_t chunk = size > 1 ? data[1] : 0;
  for (size_t i = 0; i < size;) {
    if (bulk.pending()) {
      bulk.run(budget);
      continue;
    }
    uint8_t need = bulk.bulk_need(times[i]);
    if (need) {
      size_t k = 1 + (chunk++ % 8);
      if (k > need) k = need;
      if (k > size - i) k = size - i;
      for (size_t j = 1; j < k; ++j)  // a chunk's bytes share one time, as in the firmware
        if (times[i + j] != times[i]) { k = j; break; }
      memcpy(bulk.bulk_dst(), data + i, k);
      bulk.bulk_done((uint8_t)k, times[i]);
      i += k;
      continue;
    }
    bulk.push(data[i], times[i]);
    ++i;
    bulk.run(budget);
  }
  while (!bulk.run(budget)) {
  }
  bulk.poll(t + PROTO_INTERBYTE_TIMEOUT_US + 1);
  if (!bulk.idle()) abort();
  if (memcmp(&parser.counters(), &bulk.counters(), sizeof(proto::ParserCounters)) != 0) abort();

  board.reset();
  Controller* ctrl = new Controller();
  t = 1000;
  ctrl->begin(t, 1);
  for (size_t i = 0; i < size; ++i) {
    ctrl->on_byte(data[i], t);
    if ((i & 7) == 7) {
      t += 700;
      ctrl->poll(t);
      for (int m = 0; m < 3; ++m)
        if (board.pwm[m] > PROTO_PWM_MAX || board.pwm[m] < -PROTO_PWM_MAX) abort();
    }
    board.tx.clear();
  }
  delete ctrl;
  return 0;
}
