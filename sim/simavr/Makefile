# smactl-simavr: the firmware-in-simavr harness (see README.md).
#   make -C sim/simavr      -> build/smactl-simavr
# Needs Debian's libsimavr-dev, libelf-dev and pkg-config.

CC      ?= gcc
PKGS    := simavrparts simavr
CFLAGS  ?= -O2 -g
CFLAGS  += -std=c99 -Wall -Wextra -Werror $(shell pkg-config --cflags $(PKGS))
LDLIBS  += $(shell pkg-config --libs $(PKGS)) -lelf -lpthread

BUILD   := build

.PHONY: all clean

all: $(BUILD)/smactl-simavr

$(BUILD)/smactl-simavr: smactl_simavr.c Makefile
	@pkg-config --exists $(PKGS) || { echo "pkg-config cannot find $(PKGS): apt-get install libsimavr-dev libelf-dev pkg-config" >&2; exit 1; }
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $< -o $@ $(LDLIBS)

clean:
	rm -rf $(BUILD)
