// A fake board for the native tests: motor outputs, encoder counters, sensors, serial TX.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include <vector>

struct FakeBoard {
  int16_t pwm[3] = {0, 0, 0};
  int32_t counts[3] = {0, 0, 0};
  int8_t dir[3] = {1, 1, 1};
  bool home[3] = {false, false, false};
  std::vector<uint8_t> tx;
  size_t tx_room = 1 << 20;  // bytes hal_serial_write accepts before it refuses
  int motor_writes = 0;
  uint16_t rx_overflow = 0;  // what the UART driver would report
  uint16_t rx_hw_errors = 0;
  void reset() { *this = FakeBoard(); }
};

extern FakeBoard board;
