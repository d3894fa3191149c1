// Differential-test helper: runs the firmware's parser (its bounded push/run path and its
// fast path for frame bodies, as the firmware loop uses them) over byte streams read from stdin
// (each as a little-endian u32 length then the bytes, no time gaps) and prints one line per
// stream: the counters, then type:seq:payload-hex of every frame delivered.
#include <stdio.h>

#include <string>
#include <vector>

#include "core/protocol.h"

static std::string out;

static void on_frame(const proto::Frame& f, void*) {
  char buf[16];
  snprintf(buf, sizeof buf, " %u:%u:", f.type, f.seq);
  out += buf;
  for (uint8_t i = 0; i < f.len; ++i) {
    snprintf(buf, sizeof buf, "%02x", f.payload[i]);
    out += buf;
  }
}

int main() {
  unsigned char hdr[4];
  while (fread(hdr, 1, 4, stdin) == 4) {
    size_t n = hdr[0] | (hdr[1] << 8) | (hdr[2] << 16) | ((size_t)hdr[3] << 24);
    std::vector<unsigned char> data(n);
    if (n && fread(data.data(), 1, n, stdin) != n) return 1;
    proto::Parser p(&on_frame, nullptr);
    out.clear();
    // the firmware loop's paths (sketch/falcon_fw.ino): small slices of parser work, and the
    // fast path copying a frame's body in chunks of 1..5 bytes (the results equal feed())
    size_t i = 0, chunk = 0;
    while (i < n) {
      if (p.pending()) {
        p.run(7);
        continue;
      }
      uint8_t need = p.bulk_need(0);
      if (need) {
        size_t k = 1 + chunk++ % 5;
        if (k > need) k = need;
        if (k > n - i) k = n - i;
        for (size_t j = 0; j < k; ++j) p.bulk_dst()[j] = data[i + j];
        p.bulk_done((uint8_t)k, 0);
        i += k;
        continue;
      }
      p.push(data[i++], 0);
      p.run(7);
    }
    while (!p.run(7)) {
    }
    const proto::ParserCounters& c = p.counters();
    printf("%u %u %u %u %u%s\n", (unsigned)c.frames_ok, (unsigned)c.dropped_bytes,
           (unsigned)c.crc_errors, (unsigned)c.length_errors, (unsigned)c.timeouts, out.c_str());
  }
  return 0;
}
