/* startup.c -- board file of nhmpc-codegen (not generated code): the Cortex-M7 vector table
 * and reset handler for the MPS2 AN500 (mps2_an500.ld places .nh_vectors at address 0, where
 * the core reads its initial stack pointer and reset vector).  This is board code, so it may
 * own the vector table and the stack; the controller itself has no global state. */
#include <stdint.h>
#include <string.h>

extern uint32_t __nh_data_start[], __nh_data_end[], __nh_data_load[];
extern uint32_t __nh_bss_start[], __nh_bss_end[];
extern uint32_t __nh_stack_top[], __nh_stack_limit[];

void nh_board_reset(void);
void nh_board_fault(void);
void nh_board_start(void);                  /* board.c: clock, command line, main, exit */

#define NH_STACK_PAINT 0x5AA5C33Cu          /* unused stack words keep it (board.c measures) */

/* CPACR: full access to the coprocessors CP10 and CP11, i.e. the FPU.  Kept in a function of
 * its own that touches no floating-point register, called before any code that may. */
static void __attribute__((noinline)) nh_board_enable_fpu(void)
{
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm volatile ("dsb\n\tisb" ::: "memory");
}

static void __attribute__((noinline)) nh_board_init_memory(void)
{
    uintptr_t data = (uintptr_t)__nh_data_start, load = (uintptr_t)__nh_data_load;
    uintptr_t sp, p;
    size_t n = (size_t)((uintptr_t)__nh_data_end - data);
    if (n > 0 && data != load) memcpy(__nh_data_start, __nh_data_load, n);
    memset(__nh_bss_start, 0, (size_t)((uintptr_t)__nh_bss_end - (uintptr_t)__nh_bss_start));
    /* paint the stack below this frame (256 bytes of margin under the stack pointer) */
    __asm volatile ("mov %0, sp" : "=r"(sp));
    for (p = (uintptr_t)__nh_stack_limit; p + 256u < sp; p += 4u)
        *(volatile uint32_t *)p = NH_STACK_PAINT;
}

void nh_board_reset(void)
{
    nh_board_enable_fpu();
    nh_board_init_memory();
    nh_board_start();                       /* does not return */
    for (;;) {}
}

/* newlib's __libc_init_array/__libc_fini_array call these (crti.o, which -nostartfiles
 * leaves out, would have them): nothing to do, no C++ here.  Linked without --gc-sections
 * (FW_GC=0) they are referenced. */
void _init(void);
void _fini(void);
void _init(void) {}
void _fini(void) {}

/* any fault: leave qemu with a non-zero exit code (semihosting SYS_EXIT, reason
 * ADP_Stopped_RunTimeErrorUnknown) instead of hanging */
void nh_board_fault(void)
{
    register uint32_t r0 __asm("r0") = 0x18u;
    register uint32_t r1 __asm("r1") = 0x20023u;
    __asm volatile ("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    for (;;) {}
}

/* the CMSDK timer 1 interrupt (IRQ 9): board.c's sampling profiler when built with
 * -DNH_BOARD_PROFILE, otherwise never enabled */
void nh_board_irq_timer1(void) __attribute__((weak, alias("nh_board_fault")));

/* initial SP, reset, NMI, HardFault, MemManage, BusFault, UsageFault, ..., SVC, ..., PendSV,
 * SysTick, then the board's IRQ 0..9 (only IRQ 9 is used) */
__attribute__((section(".nh_vectors"), used))
static void (*const nh_board_vectors[16 + 10])(void) = {
    (void (*)(void))(uintptr_t)__nh_stack_top, nh_board_reset,
    nh_board_fault, nh_board_fault, nh_board_fault, nh_board_fault, nh_board_fault,
    0, 0, 0, 0, nh_board_fault, nh_board_fault, 0, nh_board_fault, nh_board_fault,
    nh_board_fault, nh_board_fault, nh_board_fault, nh_board_fault, nh_board_fault,
    nh_board_fault, nh_board_fault, nh_board_fault, nh_board_fault, nh_board_irq_timer1,
};
