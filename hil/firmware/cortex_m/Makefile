# The Cortex-M replay image of the exported float32 controller, for QEMU's MPS2 boards
# (hil.bench.target_run drives it; see hil/firmware/README.md, "Cortex-M targets"):
#   make TARGET=cortex-m7|cortex-m4 GEN=DIR BUILD=DIR [MODE=0|1|2 EVERY=N K=N]
# GEN holds the generated ctrl.h (`mptsc export --format c-header`, prefix ctl) and
# replay_data.h (the host's states and inputs); the image is BUILD/replay.elf, its
# disassembly BUILD/replay.dis. MODE: 0 check every sample, 1 time every EVERY-th sample
# (K calls), 2 profile every EVERY-th sample (replay.c).

TARGET ?= cortex-m7
GEN ?= build/gen
BUILD ?= build/$(TARGET)
MODE ?= 0
EVERY ?= 1
K ?= 100
OPT ?= -O2
CROSS ?= arm-none-eabi-

ifeq ($(TARGET),cortex-m7)
CPU := -mcpu=cortex-m7 -mfpu=fpv5-sp-d16 -mfloat-abi=hard
else ifeq ($(TARGET),cortex-m4)
CPU := -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard
else
$(error TARGET must be cortex-m7 or cortex-m4, got '$(TARGET)')
endif

CC := $(CROSS)gcc
# the exported header defines every entry point static: the ones this image does not call
# are unused (-Wno-unused-function)
CFLAGS_ALL := $(CPU) -mthumb -std=c99 $(OPT) -ffp-contract=off -g -ffunction-sections \
	-Wall -Wextra -Werror -Wdouble-promotion -Wno-unused-function \
	-DREPLAY_MODE=$(MODE) -DREPLAY_EVERY=$(EVERY) -DREPLAY_K=$(K) -I. -I$(GEN) $(CFLAGS)
LDFLAGS_ALL := $(CPU) -mthumb -nostdlib -T cortex_m.ld -Wl,--gc-sections
LDLIBS := -lc -lm -lgcc

OBJ := $(BUILD)/startup.o $(BUILD)/replay.o $(BUILD)/controller.o

.PHONY: all clean
all: $(BUILD)/replay.elf $(BUILD)/replay.dis

$(BUILD)/%.o: %.c target.h controller.h $(GEN)/ctrl.h $(GEN)/replay_data.h
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS_ALL) -c $< -o $@
$(BUILD)/replay.elf: $(OBJ) cortex_m.ld
	$(CC) $(LDFLAGS_ALL) $(OBJ) -o $@ $(LDLIBS)
$(BUILD)/replay.dis: $(BUILD)/replay.elf
	$(CROSS)objdump -d $< > $@

clean:
	rm -rf $(BUILD)
