# The example firmware loop: generate the controller, build the closed loop, run it.
#
#   make run                      host build (cc), prints the final positions
#   make arm                      cross-compile for a Cortex-M4F, print text/data/bss
#   make qemu                     run the ARM build on QEMU's mps2-an386 (Cortex-M4 + FPU)
#   make run SCENARIO=triangle DT=0.005 T_FINAL=10 PRECISION=float
#
# Needs: navsym on PATH (or NAVSYM=...), a C compiler; for arm/qemu the Debian packages
# gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm.

SCENARIO  ?= diamond
PRECISION ?= double
DT        ?= 0.01
T_FINAL   ?= 20.0
BUILD     ?= build/$(SCENARIO)-$(PRECISION)
NAVSYM    ?= navsym
CC        ?= cc
ARM_CC    ?= arm-none-eabi-gcc
ARM_SIZE  ?= arm-none-eabi-size
QEMU      ?= qemu-system-arm

WARN   = -std=c99 -pedantic -Wall -Wextra -Werror
CFLAGS ?= -O2
LOOP   = -DDT=$(DT) -DT_FINAL=$(T_FINAL)
ARM_FLAGS = -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard -mthumb -Os

GEN = $(BUILD)/navctrl.c $(BUILD)/navctrl.h $(BUILD)/navctrl_scenario.h

.PHONY: all run arm qemu clean FORCE
all: $(BUILD)/loop

# The generated code depends on the scenario (a built-in name or a TOML file) and on navsym
# itself, which make cannot see: regenerate on every build into $(BUILD)/.gen and copy a file
# over only if its contents changed (so an unchanged controller is not recompiled, and a
# changed scenario never leaves stale code behind).
GEN_FILES = navctrl.c navctrl.h navctrl_scenario.h
$(BUILD)/navctrl.c: FORCE
	mkdir -p $(BUILD)
	$(NAVSYM) codegen $(SCENARIO) --out $(BUILD)/.gen --precision $(PRECISION) --force --json > $(BUILD)/codegen.json
	for f in $(GEN_FILES); do cmp -s $(BUILD)/.gen/$$f $(BUILD)/$$f || cp $(BUILD)/.gen/$$f $(BUILD)/$$f; done

$(BUILD)/navctrl.h $(BUILD)/navctrl_scenario.h: $(BUILD)/navctrl.c

# Always relinked: DT and T_FINAL are compile-time macros.
$(BUILD)/loop: main.c $(GEN) FORCE
	$(CC) $(WARN) $(CFLAGS) $(LOOP) -I$(BUILD) main.c $(BUILD)/navctrl.c -lm -o $@

run: $(BUILD)/loop
	$(BUILD)/loop

$(BUILD)/loop.elf: main.c arm/startup.c arm/mps2_an386.ld $(GEN) FORCE
	$(ARM_CC) $(WARN) $(ARM_FLAGS) $(LOOP) -I$(BUILD) -nostartfiles --specs=nosys.specs \
	  -T arm/mps2_an386.ld arm/startup.c main.c $(BUILD)/navctrl.c -lm -o $@

arm: $(BUILD)/loop.elf
	$(ARM_SIZE) $(BUILD)/loop.elf

qemu: $(BUILD)/loop.elf
	timeout 300 $(QEMU) -M mps2-an386 -nographic -monitor none -serial none \
	  -semihosting-config enable=on,target=native -kernel $(BUILD)/loop.elf

clean:
	rm -rf build
