# falcon-twin firmware: Arduino Uno build (Debian gcc-avr + arduino-core-avr), native tests,
# fuzzing and the simavr emulator host.
#
#   make                 firmware ELF/HEX for the Uno at 1 Mbaud; prints flash and RAM use
#   make BAUD=115200     the same at another baud rate (build/falcon_fw_115200.elf)
#   make ENCODER=quadrature   channel B on D10-D12, x2 decoding (build/falcon_fw_quad.elf)
#   make all-bauds       every variant the tests and the benchmark use (both baud rates, both
#                        encoder modes, the test builds)
#   make sim             the emulator host build/falcon_sim (simavr)
#   make test            native unit tests of the core under ASan + UBSan (doctest)
#   make fuzz FUZZ_RUNS=200000   libFuzzer on the parser (clang), bounded
#   make upload PORT=/dev/ttyACM0   flash a real Uno with avrdude (Optiboot, 115200)
SHELL := /bin/bash
BUILD ?= build
BAUD ?= 1000000
ENCODER ?= single
ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR := $(ARDUINO_DIR)/cores/arduino
VARIANT_DIR := $(ARDUINO_DIR)/variants/standard
MCU := atmega328p
F_CPU := 16000000L
FLASH_MAX := 32256   # 32 KB less the 512 B Optiboot bootloader
RAM_MAX := 2048
LIMIT_PCT := 90

AVR_CC := avr-gcc
AVR_CXX := avr-g++
AVR_FLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
  -Os -g -ffunction-sections -fdata-sections -flto -Wall \
  -DSERIAL_RX_BUFFER_SIZE=256 -DSERIAL_TX_BUFFER_SIZE=128 \
  -I$(CORE_DIR) -I$(VARIANT_DIR)
AVR_CFLAGS := $(AVR_FLAGS) -std=gnu11
# gcc-avr 5.4 lacks DECIMAL_DIG in C++11 mode, which WString.cpp needs.
AVR_CXXFLAGS := $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -fpermissive \
  -DDECIMAL_DIG=__DECIMAL_DIG__
AVR_LDFLAGS := -mmcu=$(MCU) -Os -flto -fuse-linker-plugin -Wl,--gc-sections

CORE_C := $(wildcard $(CORE_DIR)/*.c)
CORE_CPP := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(BUILD)/arduino/%.o,$(CORE_C) $(CORE_CPP) $(CORE_S))
FW_SRC := core/protocol.cpp core/pid.cpp core/controller.cpp avr/hal_avr.cpp avr/uart.cpp
FW_HDR := $(wildcard core/*.h avr/*.h)

ifeq ($(BAUD),1000000)
FW_NAME := falcon_fw
else
FW_NAME := falcon_fw_$(BAUD)
endif
# ENCODER=quadrature: two channels per encoder, x2 decoding, no direction latch (_quad)
ifeq ($(ENCODER),quadrature)
FW_NAME := $(FW_NAME)_quad
AVR_CXXFLAGS += -DFALCON_ENCODER_QUADRATURE=1
else ifneq ($(ENCODER),single)
$(error ENCODER must be single or quadrature, got '$(ENCODER)')
endif
# TEST_HOOKS=1: the emulator-test build (adds HANG_FOR_TEST, for the hardware-watchdog test)
ifeq ($(TEST_HOOKS),1)
FW_NAME := $(FW_NAME)_test
AVR_CXXFLAGS += -DFALCON_TEST_HOOKS
endif
FW_OBJ := $(patsubst %.cpp,$(BUILD)/$(FW_NAME)/%.o,$(FW_SRC)) $(BUILD)/$(FW_NAME)/sketch.o
ELF := $(BUILD)/$(FW_NAME).elf

.PHONY: firmware all-bauds sim test fuzz upload size clean
firmware: $(ELF) $(BUILD)/$(FW_NAME).hex size

all-bauds:
	$(MAKE) BAUD=1000000 firmware
	$(MAKE) BAUD=115200 firmware
	$(MAKE) BAUD=1000000 TEST_HOOKS=1 firmware
	$(MAKE) BAUD=1000000 ENCODER=quadrature firmware
	$(MAKE) BAUD=115200 ENCODER=quadrature firmware
	$(MAKE) BAUD=1000000 ENCODER=quadrature TEST_HOOKS=1 firmware

$(BUILD)/arduino/%.c.o: $(CORE_DIR)/%.c Makefile
	@mkdir -p $(dir $@)
	@$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@
$(BUILD)/arduino/%.cpp.o: $(CORE_DIR)/%.cpp Makefile
	@mkdir -p $(dir $@)
	@$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@
$(BUILD)/arduino/%.S.o: $(CORE_DIR)/%.S Makefile
	@mkdir -p $(dir $@)
	@$(AVR_CC) $(AVR_CFLAGS) -x assembler-with-cpp -c $< -o $@
$(BUILD)/arduino/core.a: $(CORE_OBJ)
	@rm -f $@ && avr-gcc-ar rcs $@ $^

$(BUILD)/$(FW_NAME)/%.o: %.cpp $(FW_HDR) Makefile
	@mkdir -p $(dir $@)
	@$(AVR_CXX) $(AVR_CXXFLAGS) -DFALCON_BAUD=$(BAUD) -c $< -o $@
$(BUILD)/$(FW_NAME)/sketch.o: sketch/falcon_fw.ino $(FW_HDR) Makefile
	@mkdir -p $(dir $@)
	@$(AVR_CXX) $(AVR_CXXFLAGS) -DFALCON_BAUD=$(BAUD) -x c++ -include Arduino.h -c $< -o $@

$(ELF): $(FW_OBJ) $(BUILD)/arduino/core.a
	$(AVR_CC) $(AVR_LDFLAGS) -o $@ $(FW_OBJ) $(BUILD)/arduino/core.a -lm
$(BUILD)/$(FW_NAME).hex: $(ELF)
	avr-objcopy -O ihex -R .eeprom $< $@

# Flash = .text + .data, RAM = .data + .bss (stack comes on top). Fails above LIMIT_PCT.
size: $(ELF)
	@set -e; read text data bss rest <<< "$$(avr-size $(ELF) | tail -1)"; \
	flash=$$((text + data)); ram=$$((data + bss)); \
	printf '%s: flash %d / %d B (%d%%), RAM %d / %d B (%d%%)\n' $(ELF) $$flash $(FLASH_MAX) \
	  $$((100 * flash / $(FLASH_MAX))) $$ram $(RAM_MAX) $$((100 * ram / $(RAM_MAX))); \
	if [ $$((100 * flash)) -gt $$(($(LIMIT_PCT) * $(FLASH_MAX))) ]; then \
	  echo "error: flash use above $(LIMIT_PCT)%"; exit 1; fi; \
	if [ $$((100 * ram)) -gt $$(($(LIMIT_PCT) * $(RAM_MAX))) ]; then \
	  echo "error: RAM use above $(LIMIT_PCT)%"; exit 1; fi

# ---- emulator host ------------------------------------------------------------------------
sim: $(BUILD)/falcon_sim
$(BUILD)/falcon_sim: sim/falcon_sim.c sim/board_pins.h sim/motor_model.h
	@mkdir -p $(BUILD)
	cc -O2 -Wall -Wextra -std=gnu11 -I/usr/include/simavr -o $@ $< -lsimavr -lm

# ---- native tests and fuzzing -------------------------------------------------------------
CORE_SRC := core/protocol.cpp core/pid.cpp core/controller.cpp
SAN := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
$(BUILD)/test_core: tests/test_core.cpp tests/fake_hal.cpp tests/fake_hal.h $(CORE_SRC) $(FW_HDR)
	@mkdir -p $(BUILD)
	g++ -std=c++17 -g -O1 -Wall -Wextra $(SAN) -I. -o $@ tests/test_core.cpp tests/fake_hal.cpp $(CORE_SRC)
# the same tests on the quadrature build of the core (FALCON_ENCODER_QUADRATURE)
$(BUILD)/test_core_quad: tests/test_core.cpp tests/fake_hal.cpp tests/fake_hal.h $(CORE_SRC) $(FW_HDR)
	@mkdir -p $(BUILD)
	g++ -std=c++17 -g -O1 -Wall -Wextra $(SAN) -DFALCON_ENCODER_QUADRATURE=1 -I. -o $@ tests/test_core.cpp tests/fake_hal.cpp $(CORE_SRC)
# the core on the fake HAL driven by a script on stdin: the Python board loop's parity test
# (tests/test_plant_board.py); no FMA contraction: IEEE single precision, one rounding per op
$(BUILD)/board_loop: tests/board_loop.cpp tests/fake_hal.cpp tests/fake_hal.h $(CORE_SRC) $(FW_HDR)
	@mkdir -p $(BUILD)
	g++ -std=c++17 -O1 -Wall -Wextra $(SAN) -ffp-contract=off -I. -o $@ tests/board_loop.cpp tests/fake_hal.cpp $(CORE_SRC)
$(BUILD)/board_loop_quad: tests/board_loop.cpp tests/fake_hal.cpp tests/fake_hal.h $(CORE_SRC) $(FW_HDR)
	@mkdir -p $(BUILD)
	g++ -std=c++17 -O1 -Wall -Wextra $(SAN) -ffp-contract=off -DFALCON_ENCODER_QUADRATURE=1 -I. -o $@ tests/board_loop.cpp tests/fake_hal.cpp $(CORE_SRC)
# the emulator's motor plant (sim/motor_model.h) on a duty sequence, natively: its check
# against the Python plant (tests/test_emulator_plant.py)
$(BUILD)/plant_motor: tests/plant_motor.c sim/motor_model.h sim/board_pins.h
	@mkdir -p $(BUILD)
	cc -O2 -Wall -Wextra -std=gnu11 -I. -o $@ tests/plant_motor.c -lm
test: $(BUILD)/test_core $(BUILD)/test_core_quad
	$(BUILD)/test_core
	$(BUILD)/test_core_quad

$(BUILD)/parse_stream: tests/parse_stream.cpp core/protocol.cpp core/protocol.h
	@mkdir -p $(BUILD)
	g++ -std=c++17 -O1 $(SAN) -I. -o $@ tests/parse_stream.cpp core/protocol.cpp

FUZZ_RUNS ?= 200000
$(BUILD)/fuzz_parser: tests/fuzz_parser.cpp tests/fake_hal.cpp $(CORE_SRC) $(FW_HDR)
	@mkdir -p $(BUILD)
	clang++ -std=c++17 -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -I. -o $@ tests/fuzz_parser.cpp tests/fake_hal.cpp $(CORE_SRC)
fuzz: $(BUILD)/fuzz_parser
	@mkdir -p $(BUILD)/fuzz_corpus
	$(BUILD)/fuzz_parser -runs=$(FUZZ_RUNS) -seed=1 -max_len=512 $(BUILD)/fuzz_corpus tests/fuzz_seeds

# ---- a real board ---------------------------------------------------------------------------
upload: $(BUILD)/$(FW_NAME).hex
	@test -n "$(PORT)" || { echo "usage: make upload PORT=/dev/ttyACM0 [BAUD=...]"; exit 2; }
	@command -v avrdude >/dev/null || { echo "avrdude is missing: apt-get install avrdude"; exit 2; }
	avrdude -p $(MCU) -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
