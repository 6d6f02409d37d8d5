# smactl firmware (ATmega328P / Arduino Uno, bare avr-libc) and its host tests.
#
#   make                       build/smactl_fw.elf + .hex, prints flash/RAM use
#   make test-build            build/smactl_fw_test.elf + .hex (TEST_HANG=1, for simavr tests)
#   make host-test             unit tests of proto.c on the host (gcc, ASan/UBSan), vectors.txt
#   make fuzz [FUZZ_N=...]     seeded random/mutated frames into the parser under ASan/UBSan
#   make diff-driver           build/host/diff_proto: proto.c as the firmware drives it, for the
#                              differential test against the Python virtual MCU
#   make upload PORT=/dev/ttyACM0    flash the Uno with avrdude (Optiboot, 115200)
#
# Options (make VAR=value): BAUD (250000, exact at 16 MHz; 115200 is +2.1 % off), DUTY_MAX (duty ceiling, 0..10000 in
# 0.01 %), RESET_CAUSE_R2 (1 with Optiboot >= 5: see smactl_fw.c), FUZZ_N, FUZZ_SEED.  Packages: gcc-avr avr-libc (firmware), gcc (host), avrdude.

MCU      ?= atmega328p
F_CPU    ?= 16000000UL
BAUD     ?= 250000
DUTY_MAX ?= 10000
RESET_CAUSE_R2 ?= 0
PORT     ?= /dev/ttyACM0
FUZZ_N   ?= 200000
FUZZ_SEED ?= 1

BUILD    := build
AVR_CC   := avr-gcc
AVR_OBJCOPY := avr-objcopy
AVR_SIZE := avr-size
HOST_CC  ?= gcc

AVR_CFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DBAUD=$(BAUD)UL -DDUTY_MAX=$(DUTY_MAX)u -DRESET_CAUSE_R2=$(RESET_CAUSE_R2) \
	-std=gnu99 -Os -g -Wall -Wextra -Werror -ffunction-sections -fdata-sections
AVR_LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections

HOST_CFLAGS := -std=c99 -O1 -g -Wall -Wextra -Werror -fno-omit-frame-pointer \
	-fsanitize=address,undefined -fno-sanitize-recover=all

FW_SRC := smactl_fw.c proto.c
FW_HDR := proto.h

.PHONY: all test-build host-test fuzz diff-driver upload clean size FORCE

all: $(BUILD)/smactl_fw.hex size

test-build: $(BUILD)/smactl_fw_test.hex
	@$(AVR_SIZE) $(BUILD)/smactl_fw_test.elf | tail -n 1 | \
		awk '{printf "smactl_fw_test.elf: flash %d bytes, RAM %d bytes (static)\n", $$1+$$2, $$2+$$3}'

size: $(BUILD)/smactl_fw.elf
	@$(AVR_SIZE) $< | tail -n 1 | \
		awk '{printf "smactl_fw.elf: flash %d bytes (limit 8192), RAM %d bytes static (limit 1024)\n", $$1+$$2, $$2+$$3}'

# Rebuild when the options (BAUD, DUTY_MAX, ...) change, not only the sources.
$(BUILD)/avr_flags: FORCE | $(BUILD)
	@echo '$(AVR_CFLAGS)' | cmp -s - $@ || echo '$(AVR_CFLAGS)' > $@

$(BUILD)/smactl_fw.elf: $(FW_SRC) $(FW_HDR) Makefile $(BUILD)/avr_flags | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -DTEST_HANG=0 $(FW_SRC) $(AVR_LDFLAGS) -o $@

$(BUILD)/smactl_fw_test.elf: $(FW_SRC) $(FW_HDR) Makefile $(BUILD)/avr_flags | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -DTEST_HANG=1 $(FW_SRC) $(AVR_LDFLAGS) -o $@

$(BUILD)/%.hex: $(BUILD)/%.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

$(BUILD):
	mkdir -p $(BUILD)

# ---- host tests ----------------------------------------------------------------------------

TEST_SRC := proto.c test/vectors.c
TEST_HDR := proto.h test/vectors.h

$(BUILD)/host/test_proto: test/test_proto.c $(TEST_SRC) $(TEST_HDR) Makefile
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -DTEST_HANG=0 test/test_proto.c $(TEST_SRC) -o $@

$(BUILD)/host/test_proto_testbuild: test/test_proto.c $(TEST_SRC) $(TEST_HDR) Makefile
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -DTEST_HANG=1 -DDUTY_MAX=6000u test/test_proto.c $(TEST_SRC) -o $@

$(BUILD)/host/fuzz_proto: test/fuzz_proto.c $(TEST_SRC) $(TEST_HDR) Makefile
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -DTEST_HANG=1 test/fuzz_proto.c $(TEST_SRC) -o $@

$(BUILD)/host/test_proto_6005: test/test_proto.c $(TEST_SRC) $(TEST_HDR) Makefile
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -DTEST_HANG=0 -DDUTY_MAX=6005u test/test_proto.c $(TEST_SRC) -o $@

host-test: $(BUILD)/host/test_proto $(BUILD)/host/test_proto_testbuild $(BUILD)/host/test_proto_6005
	$(BUILD)/host/test_proto vectors.txt
	$(BUILD)/host/test_proto_testbuild vectors.txt
	$(BUILD)/host/test_proto_6005 vectors.txt

# The differential test's C side: proto.c driven as smactl_fw.c drives it (tests/test_mcu_differential.py)
$(BUILD)/host/diff_proto: test/diff_proto.c $(TEST_SRC) $(TEST_HDR) Makefile
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -DTEST_HANG=0 -DDUTY_MAX=$(DUTY_MAX)u test/diff_proto.c $(TEST_SRC) -o $@

diff-driver: $(BUILD)/host/diff_proto

fuzz: $(BUILD)/host/fuzz_proto
	$(BUILD)/host/fuzz_proto vectors.txt $(FUZZ_N) $(FUZZ_SEED)

# ---- lab -------------------------------------------------------------------------------------

upload: $(BUILD)/smactl_fw.hex
	avrdude -p m328p -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
