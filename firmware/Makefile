# twin firmware: the portable core on the host, the whole firmware for the STM32F405.
#
#   make -C firmware test     host gcc: build the core's unit tests and run them
#   make -C firmware host     host gcc: build/host/replay (the C replay harness)
#   make -C firmware stm32    arm-none-eabi-gcc: build/stm32/twin.elf/.bin/.hex,
#                             its flash/RAM use and the cycle budget
#   make -C firmware qemu     build/qemu/replay.elf: the core as compiled for the target,
#                             for a replay on QEMU's netduinoplus2 (an STM32F405)
#   make -C firmware clean
#
# The parameter header build/gen/twin_params.h is generated from assets/params/
# by tools/gen_firmware_params.py (a build output: never edited, never committed).

PYTHON ?= python3
HOST_CC ?= gcc
ARM_PREFIX ?= arm-none-eabi-
ARM_CC := $(ARM_PREFIX)gcc
ARM_SIZE := $(ARM_PREFIX)size
ARM_OBJCOPY := $(ARM_PREFIX)objcopy
ARM_OBJDUMP := $(ARM_PREFIX)objdump

REPO := ..
BUILD := build
GEN := $(BUILD)/gen/twin_params.h
PARAM_SOURCES := $(addprefix $(REPO)/assets/params/,controller.toml gains.toml motor.toml encoder.toml imu.toml)
GEN_DEPS := $(REPO)/tools/gen_firmware_params.py $(PARAM_SOURCES) \
            $(addprefix $(REPO)/twin/,rig/controller.py rig/plant.py rig/encoder.py sensor/imu_config.py params.py)

# The portable core: no hardware access; built for the host (tests, replay) and the target.
CORE_SRC := core/sequence_controller.c core/as5048a.c core/commutation.c core/max21100.c \
            core/crc16.c core/cobs.c core/protocol.c core/device.c
CORE_HDR := $(wildcard core/*.h)
BOARD_SRC := $(wildcard board/*.c)
BOARD_HDR := $(wildcard board/*.h)
LDSCRIPT := board/stm32f405rg.ld

# Both builds: C11, strict warnings, IEEE float32 arithmetic. -ffp-contract=off
# keeps a*b + c*d as two roundings on both machines (the Cortex-M4 has VFMA,
# x86-64 without -mfma has none), so the host build is the target's arithmetic.
COMMON_CFLAGS := -std=c11 -O2 -g -Wall -Wextra -Werror -Wshadow \
                 -ffp-contract=off -fno-fast-math -Icore -I$(BUILD)/gen

HOST_CFLAGS := $(COMMON_CFLAGS) -D_POSIX_C_SOURCE=200809L
HOST_LDLIBS := -lm

# Cortex-M4F: Thumb-2, single-precision FPU, hard-float ABI (the brief's flags).
ARM_ARCH := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
ARM_CFLAGS := $(COMMON_CFLAGS) $(ARM_ARCH) -Wdouble-promotion -Iboard -ffunction-sections -fdata-sections \
              -fno-common
ARM_LDFLAGS := $(ARM_ARCH) -T$(LDSCRIPT) -nostartfiles -Wl,--gc-sections -Wl,-Map=$(BUILD)/stm32/twin.map \
               -Wl,--print-memory-usage --specs=nano.specs --specs=nosys.specs
ARM_LDLIBS := -lm

.PHONY: all test host stm32 qemu gen clean
all: test host

gen: $(GEN)
$(GEN): $(GEN_DEPS)
	$(PYTHON) $(REPO)/tools/gen_firmware_params.py --out $@

# ---- host -------------------------------------------------------------------
HOST_TESTS := $(BUILD)/host/test_core $(BUILD)/host/test_protocol

$(BUILD)/host/test_core: host/test_core.c $(CORE_SRC) $(CORE_HDR) $(GEN)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -o $@ host/test_core.c $(CORE_SRC) $(HOST_LDLIBS)

$(BUILD)/host/test_protocol: host/test_protocol.c $(CORE_SRC) $(CORE_HDR) $(GEN)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -o $@ host/test_protocol.c $(CORE_SRC) $(HOST_LDLIBS)

$(BUILD)/host/replay: host/replay.c $(CORE_SRC) $(CORE_HDR) $(GEN)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -o $@ host/replay.c $(CORE_SRC) $(HOST_LDLIBS)

$(BUILD)/host/protocol_vectors: host/protocol_vectors.c $(CORE_SRC) $(CORE_HDR) $(GEN)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -o $@ host/protocol_vectors.c $(CORE_SRC) $(HOST_LDLIBS)

host: $(BUILD)/host/replay $(BUILD)/host/protocol_vectors

test: $(HOST_TESTS)
	@for t in $(HOST_TESTS); do echo "$$t"; ./$$t || exit 1; done

# ---- STM32F405 --------------------------------------------------------------
ARM_SRC := $(CORE_SRC) $(BOARD_SRC)
ARM_OBJ := $(patsubst %.c,$(BUILD)/stm32/%.o,$(ARM_SRC))

$(BUILD)/stm32/%.o: %.c $(CORE_HDR) $(BOARD_HDR) $(GEN) Makefile
	@mkdir -p $(dir $@)
	$(ARM_CC) $(ARM_CFLAGS) -c -o $@ $<

$(BUILD)/stm32/twin.elf: $(ARM_OBJ) $(LDSCRIPT)
	$(ARM_CC) $(ARM_LDFLAGS) -o $@ $(ARM_OBJ) $(ARM_LDLIBS)

$(BUILD)/stm32/twin.bin: $(BUILD)/stm32/twin.elf
	$(ARM_OBJCOPY) -O binary $< $@

$(BUILD)/stm32/twin.hex: $(BUILD)/stm32/twin.elf
	$(ARM_OBJCOPY) -O ihex $< $@

$(BUILD)/stm32/twin.lst: $(BUILD)/stm32/twin.elf
	$(ARM_OBJDUMP) -d --no-show-raw-insn $< > $@

stm32: $(BUILD)/stm32/twin.bin $(BUILD)/stm32/twin.hex $(BUILD)/stm32/twin.lst
	@echo "== size (text+data in flash; data+bss in SRAM; .ccm in the 64 KB CCM)"
	$(ARM_SIZE) -A $(BUILD)/stm32/twin.elf | grep -E '^(section|\.isr_vector|\.text|\.rodata|\.data|\.bss|\.ccm|\.stack)' || true
	$(ARM_SIZE) $(BUILD)/stm32/twin.elf
	$(PYTHON) $(REPO)/tools/firmware_budget.py $(BUILD)/stm32/twin.elf --objdump $(ARM_OBJDUMP)

# ---- QEMU (optional): the core, as compiled for the target, on an emulated F405 ----
QEMU_SRC := core/sequence_controller.c core/as5048a.c board/startup.c qemu/replay_qemu.c
QEMU_OBJ := $(patsubst %.c,$(BUILD)/qemu/%.o,$(QEMU_SRC))

$(BUILD)/qemu/%.o: %.c $(CORE_HDR) $(BOARD_HDR) $(GEN) Makefile
	@mkdir -p $(dir $@)
	$(ARM_CC) $(ARM_CFLAGS) -c -o $@ $<

$(BUILD)/qemu/replay.elf: $(QEMU_OBJ) $(LDSCRIPT)
	$(ARM_CC) $(ARM_ARCH) -T$(LDSCRIPT) -nostartfiles -Wl,--gc-sections --specs=nano.specs --specs=nosys.specs \
	    -o $@ $(QEMU_OBJ) $(ARM_LDLIBS)

qemu: $(BUILD)/qemu/replay.elf

clean:
	rm -rf $(BUILD)
