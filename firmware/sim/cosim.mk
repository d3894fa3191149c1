# Build rule of the lockstep co-simulation host (digital twin, issue 8):
#   make -f firmware/sim/cosim.mk        -> firmware/build/falcon_cosim
COSIM_DIR := $(dir $(lastword $(MAKEFILE_LIST)))
BUILD := $(COSIM_DIR)../build

$(BUILD)/falcon_cosim: $(COSIM_DIR)falcon_cosim.c $(COSIM_DIR)board_pins.h
	@mkdir -p $(BUILD)
	cc -O2 -Wall -Wextra -std=gnu11 -I/usr/include/simavr -o $@ $< -lsimavr -lm
