# Firmware of the Arduino Uno bridge, its host unit tests and its simavr harness.
#   make -C firmware          toolchain (installed when missing), ELF + HEX, size check
#   make -C firmware check    the C unit tests on the host, against docs/protocol_vectors.json
#   make -C firmware flash PORT=/dev/ttyACM0   upload with avrdude (optiboot, 115200)
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
.DEFAULT_GOAL := all

BUILD := build
MCU := atmega328p
F_CPU := 16000000UL
# 32 KiB less the 512-byte optiboot bootloader of the Uno; RAM is capped at 75 % of
# 2 KiB so the stack keeps at least 512 bytes.
FLASH_MAX := 32256
RAM_MAX := 1536
PORT ?= /dev/ttyACM0

# Debian packages: the AVR toolchain for the ELF (required), libsimavr for the
# harness (optional for the firmware; without it the simavr tests fail and say why).
AVR_PACKAGES := gcc-avr avr-libc binutils-avr
AVR_NEEDED := /usr/bin/avr-gcc /usr/lib/avr/include/avr/io.h
SIM_PACKAGES := simavr libsimavr-dev libelf-dev pkg-config
SIM_NEEDED := /usr/include/simavr/sim_avr.h /usr/include/libelf.h /usr/bin/pkg-config

AVR_CFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -Wall -Wextra -Werror -ffunction-sections \
              -fdata-sections -Isrc
AVR_LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections
# -fno-sanitize-recover: undefined behaviour fails the tests. By default the sanitizer
# reports it and goes on, and a read past an array that finds the right value passes.
HOST_CFLAGS := -std=c11 -O1 -g -Wall -Wextra -Werror -Isrc -fsanitize=address,undefined \
               -fno-sanitize-recover=undefined -fno-omit-frame-pointer
VECTORS := ../docs/protocol_vectors.json

C_SRC := src/bp_protocol.c src/bp_device.c
AVR_OBJ := $(patsubst src/%.c,$(BUILD)/avr/%.o,$(C_SRC)) $(BUILD)/avr/main.o

.PHONY: all toolchain sim-toolchain firmware check harness flash clean

all: firmware harness

# Installs only what is missing, so a second run is silent; apt-get update only
# when the package lists do not know the packages yet.
define apt_install
missing=0; for f in $(2); do [ -e $$f ] || missing=1; done; \
if [ $$missing = 1 ]; then \
    echo "firmware: installing $(1)"; \
    export DEBIAN_FRONTEND=noninteractive; \
    apt-get install -y -qq $(1) > $(CURDIR)/apt.log 2>&1 \
    || { apt-get update -qq >> $(CURDIR)/apt.log 2>&1 \
         && apt-get install -y -qq $(1) >> $(CURDIR)/apt.log 2>&1; } \
    || { cat $(CURDIR)/apt.log; echo "firmware: apt-get install $(1) failed (log above)"; \
         rm -f $(CURDIR)/apt.log; exit 1; }; \
    rm -f $(CURDIR)/apt.log; \
fi
endef

toolchain:
	@$(call apt_install,$(AVR_PACKAGES),$(AVR_NEEDED))

sim-toolchain:
	@$(call apt_install,$(SIM_PACKAGES),$(SIM_NEEDED))

firmware: toolchain $(BUILD)/firmware.hex
	@flash=$$(avr-size -A $(BUILD)/firmware.elf | awk '$$1==".text"||$$1==".data"{s+=$$2} END{print s}'); \
	ram=$$(avr-size -A $(BUILD)/firmware.elf | awk '$$1==".data"||$$1==".bss"||$$1==".noinit"{s+=$$2} END{print s}'); \
	awk -v f=$$flash -v r=$$ram 'BEGIN{printf "firmware: flash %d / %d bytes (%.1f %%), RAM %d / 2048 bytes (%.1f %%, limit %d)\n", f, $(FLASH_MAX), 100*f/$(FLASH_MAX), r, 100*r/2048, $(RAM_MAX)}'; \
	if [ $$flash -gt $(FLASH_MAX) ] || [ $$ram -gt $(RAM_MAX) ]; then \
	    echo "firmware: does not fit the ATmega328P with the margin"; exit 1; fi

$(BUILD)/avr/%.o: src/%.c src/*.h | $(BUILD)/avr
	@avr-gcc -std=gnu11 $(AVR_CFLAGS) -c $< -o $@

$(BUILD)/avr/main.o: src/main.cpp src/*.h | $(BUILD)/avr
	@avr-g++ -std=gnu++11 -fno-exceptions -fno-rtti $(AVR_CFLAGS) -c $< -o $@

$(BUILD)/firmware.elf: $(AVR_OBJ)
	@avr-gcc $(AVR_LDFLAGS) $^ -o $@

$(BUILD)/firmware.hex: $(BUILD)/firmware.elf
	@avr-objcopy -O ihex -R .eeprom $< $@

$(BUILD)/avr: | toolchain
	@mkdir -p $@

# ------------------------------------------------------------ host unit tests
$(BUILD)/host_tests: test/test_protocol.c test/json.h $(C_SRC) src/*.h
	@mkdir -p $(BUILD)
	@cc $(HOST_CFLAGS) test/test_protocol.c $(C_SRC) -o $@

check: toolchain $(BUILD)/host_tests
	@# The parsed vectors live as long as the process: no leak report for them.
	@ASAN_OPTIONS=detect_leaks=0 $(BUILD)/host_tests $(VECTORS)

# ------------------------------------------------------------ simavr harness
$(BUILD)/simavr_rig: sim/simavr_rig.c
	@mkdir -p $(BUILD)
	@cc -std=gnu11 -O2 -Wall -Wextra -Werror $$(pkg-config --cflags simavr) sim/simavr_rig.c \
	    -o $@ $$(pkg-config --libs --static simavr) -lelf -lutil -lpthread -lm

# Without libsimavr the harness is not built; the tests that need it fail, saying why.
harness:
	@if $(MAKE) --no-print-directory -s sim-toolchain; then \
	    $(MAKE) --no-print-directory -s $(BUILD)/simavr_rig; \
	else echo "firmware: no simavr; the firmware-in-the-loop tests will fail"; fi

flash: firmware
	@command -v avrdude > /dev/null || { echo "flash: install avrdude (apt-get install avrdude)"; exit 1; }
	avrdude -p $(MCU) -c arduino -P $(PORT) -b 115200 -D -U flash:w:$(BUILD)/firmware.hex:i

clean:
	rm -rf $(BUILD)
