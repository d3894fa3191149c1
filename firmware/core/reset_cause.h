// The cause of the last reset, from what the bootloader leaves behind. Portable (the AVR
// sketch reads the registers in .init0 and calls this; the native tests call it directly).
//
// MCUSR bits: 0x01 power-on (PORF), 0x02 external/reset pin (EXTRF, also the Uno's DTR
// auto-reset), 0x04 brown-out (BORF), 0x08 watchdog (WDRF). Bootloaders differ:
// - no bootloader (ISP-flashed): MCUSR holds the flags, r2 is meaningless;
// - Optiboot 8: leaves MCUSR as it was (clearing only WDRF when EXTRF is also set, the mark
//   of its own timeout after an external reset) and copies the original value into r2;
// - Optiboot 5 to 7: clears MCUSR and passes the flags in r2 only;
// - Optiboot 4.4 (Debian's arduino-core-avr, many Unos): clears MCUSR, passes nothing.
// Hence: MCUSR when it is non-zero, else r2 when it looks like reset flags (bits 0-3 only),
// else 0 (unknown). WDRF together with EXTRF is the bootloader's own watchdog ending its
// window after an external reset, not a hung firmware: reported as external only.
#pragma once

#include <stdint.h>

namespace rst {

enum : uint8_t { kPowerOn = 0x01, kExternal = 0x02, kBrownOut = 0x04, kWatchdog = 0x08 };

inline uint8_t resolve(uint8_t mcusr, uint8_t r2) {
  uint8_t f = mcusr ? mcusr : r2;
  if (f & 0xF0) return 0;  // not reset flags: r2 left over from before the reset
  if ((f & (kExternal | kWatchdog)) == (kExternal | kWatchdog)) f &= (uint8_t)~kWatchdog;
  return f;
}

}  // namespace rst
