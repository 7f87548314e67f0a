/*
 * Minimal bare-metal start-up for a Cortex-M4F under QEMU (mps2-an386), with ARM
 * semihosting for output and exit: enough to run main() and see what it prints.
 * Not part of the controller: firmware has its own start-up code.
 */
#include <stdint.h>

extern uint32_t _sbss, _ebss, _estack;
extern int main(void);
void Reset_Handler(void);
static void Fault_Handler(void);

/* ARM semihosting call (BKPT 0xAB on M-profile). */
static int semihost(int op, const void *arg) {
  register int r0 __asm__("r0") = op;
  register const void *r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

/* newlib's write(): stdout and stderr go to the host's standard output (":tt"). */
int _write(int fd, const char *buf, int len) {
  static int tt = -1;
  uint32_t block[3];
  (void)fd;
  if (tt < 0) {
    static const char name[] = ":tt";
    block[0] = (uint32_t)(uintptr_t)name;
    block[1] = 4u; /* mode "w" */
    block[2] = 3u; /* strlen(":tt") */
    tt = semihost(0x01 /* SYS_OPEN */, block);
  }
  block[0] = (uint32_t)tt;
  block[1] = (uint32_t)(uintptr_t)buf;
  block[2] = (uint32_t)len;
  return len - semihost(0x05 /* SYS_WRITE */, block);
}

void _exit(int status) {
  /* SYS_EXIT with ADP_Stopped_ApplicationExit (0x20026) ends QEMU with status 0; any
     other reason ends it with status 1, so a failing main() is visible to the caller. */
  semihost(0x18, (const void *)(uintptr_t)(status == 0 ? 0x20026u : 0x20024u));
  for (;;) {}
}

void Reset_Handler(void) {
  uint32_t *p;
  /* Full access to the FPU (CP10, CP11) before any floating-point instruction. */
  *(volatile uint32_t *)0xE000ED88u |= (0xFu << 20);
  __asm__ volatile("dsb\n\tisb");
  for (p = &_sbss; p < &_ebss; ++p) *p = 0u;
  _exit(main());
}

static void Fault_Handler(void) {
  static const char msg[] = "FAULT\n";
  _write(1, msg, (int)sizeof msg - 1);
  _exit(2);
}

/* The vector table: initial stack pointer, then handlers (addresses as integers, since
   ISO C does not convert function pointers to object pointers). */
#define H(f) ((uintptr_t)(f))
__attribute__((section(".isr_vector"), used))
static const uintptr_t vectors[16] = {
  (uintptr_t)&_estack, H(Reset_Handler), H(Fault_Handler), H(Fault_Handler),
  H(Fault_Handler), H(Fault_Handler), H(Fault_Handler), 0, 0, 0, 0, H(Fault_Handler),
  H(Fault_Handler), 0, H(Fault_Handler), H(Fault_Handler),
};
