#include "fake_hal.h"

#include "core/hal.h"

FakeBoard board;

void hal_motor(uint8_t i, int16_t pwm) {
  board.pwm[i] = pwm;
  ++board.motor_writes;
}
int32_t hal_counts(uint8_t i) { return board.counts[i]; }
void hal_set_count_dir(uint8_t i, int8_t dir) { board.dir[i] = dir; }
bool hal_home_active(uint8_t i) { return board.home[i]; }
uint8_t hal_serial_tx_free() {
  size_t room = board.tx_room > board.tx.size() ? board.tx_room - board.tx.size() : 0;
  return (uint8_t)(room > 255 ? 255 : room);
}
bool hal_serial_write(const uint8_t* data, uint8_t n) {
  if (board.tx.size() + n > board.tx_room) return false;
  board.tx.insert(board.tx.end(), data, data + n);
  return true;
}
void hal_serial_rx_lost(uint16_t* overflow, uint16_t* hw_errors) {
  *overflow = board.rx_overflow;
  *hw_errors = board.rx_hw_errors;
}
