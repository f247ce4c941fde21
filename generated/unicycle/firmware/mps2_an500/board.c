/* board.c -- board file of nhmpc-codegen (not generated code) for the MPS2 AN500 under
 * qemu-system-arm: the NH_CLOCK hook on the CMSDK APB timer 0, the instruction count, the
 * controller's block, the semihosting command line (argv) and the exit report.  See
 * nh_board.h.  Board state (the timer's last reading, the block's size) lives here, not in
 * the controller. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "nh_board.h"

extern char end[];                                   /* mps2_an500.ld: start of the heap */
extern uint32_t __nh_stack_top[], __nh_stack_limit[];
void initialise_monitor_handles(void);               /* librdimon: stdin/stdout/stderr */
void *_sbrk(ptrdiff_t incr);                         /* librdimon: newlib's heap */
void _exit(int status);
int main(int argc, char **argv);
void nh_board_start(void);

/* CMSDK APB timer 0 (MPS2 AN500 memory map): CTRL bit 0 enables, VALUE counts down at
 * 25 MHz and reloads from RELOAD after 0 */
#define NH_TIMER0_CTRL   (*(volatile uint32_t *)0x40000000u)
#define NH_TIMER0_VALUE  (*(volatile uint32_t *)0x40000004u)
#define NH_TIMER0_RELOAD (*(volatile uint32_t *)0x40000008u)

#define NH_STACK_PAINT 0x5AA5C33Cu                   /* as startup.c paints it */
#define NH_CALIBRATION_LOOP 500000u                  /* iterations of a 2-instruction loop */

static uint32_t nh_board_last_;                      /* the timer's last reading */
static unsigned long long nh_board_ticks_;           /* ticks since start-up */
static size_t nh_board_work_bytes_;
static char *nh_board_work_start_;                   /* NULL: no block handed out */
static unsigned long long nh_board_calibration_;

/* ticks since start-up; the 32-bit counter wraps after 171 s of the board's clock, far more
 * than the runtime lets pass between two readings (it reads the clock every iteration) */
static unsigned long long nh_board_ticks(void)
{
    uint32_t now = NH_TIMER0_VALUE;
    nh_board_ticks_ += (uint32_t)(nh_board_last_ - now);    /* counts down, modulo 2^32 */
    nh_board_last_ = now;
    return nh_board_ticks_;
}

double nh_board_clock(void)
{
    return (double)nh_board_ticks() / (double)NH_BOARD_TICK_HZ;
}

unsigned long long nh_board_instructions(void)
{
    return nh_board_ticks() * NH_BOARD_INSTRUCTIONS_PER_TICK;
}

void *nh_board_work(size_t bytes)
{
    char *top = (char *)__nh_stack_limit, *heap = (char *)_sbrk(0);
    size_t need = (bytes + 15u) / 16u * 16u;
    /* leave newlib's heap 16 KiB to grow (stdio buffers, printf's number conversion) */
    if (heap == (char *)-1 || (size_t)(top - heap) < need + 16384u) return NULL;
    nh_board_work_bytes_ = bytes;
    nh_board_work_start_ = top - need;
    return nh_board_work_start_;
}

/* the instructions a loop of 2 x NH_CALIBRATION_LOOP instructions is counted as (plus the
 * few of the two clock readings): checks the 40-instructions-per-tick conversion */
static unsigned long long nh_board_calibrate(void)
{
    uint32_t n = NH_CALIBRATION_LOOP;
    unsigned long long t0 = nh_board_instructions();
    __asm volatile ("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
    return nh_board_instructions() - t0;
}

/* at exit, on stderr: what the firmware used of the RAM, and the calibration.  Nothing
 * guards the stack's lower end or the heap's upper end at run time: if the stack used all of
 * its reserve or the heap reached the controller's block, the run's results are void and
 * the exit code becomes 3. */
static void nh_board_report(void)
{
    const uint32_t *p = __nh_stack_limit;
    size_t stack_bytes = (size_t)((char *)__nh_stack_top - (char *)__nh_stack_limit);
    char *heap_end = (char *)_sbrk(0);
    size_t heap_bytes = (size_t)(heap_end - end);
    while (p < __nh_stack_top && *p == NH_STACK_PAINT) ++p;
    fprintf(stderr, "# board mps2_an500: work_bytes %lu stack_used %lu stack_reserved %lu "
            "heap_bytes %lu calibration %llu/%lu instructions\n",
            (unsigned long)nh_board_work_bytes_, (unsigned long)((char *)__nh_stack_top - (char *)p),
            (unsigned long)stack_bytes, (unsigned long)heap_bytes, nh_board_calibration_,
            2ul * NH_CALIBRATION_LOOP);
    if (p == __nh_stack_limit || (nh_board_work_start_ != NULL && heap_end > nh_board_work_start_)) {
        fprintf(stderr, "error: the stack or the heap overran its space (mps2_an500.ld)\n");
        _exit(3);
    }
}

#ifdef NH_BOARD_PROFILE
/* A sampling profiler (build board.c with -DNH_BOARD_PROFILE): the CMSDK timer 1 interrupts
 * every NH_BOARD_PROFILE_TICKS ticks (x 40 instructions under -icount shift=0) and records
 * the interrupted program counter; at exit the firmware prints "# pc ADDRESS SAMPLES" lines
 * on stderr (map them to functions with arm-none-eabi-nm -n). */
#define NH_TIMER1_CTRL     (*(volatile uint32_t *)0x40001000u)
#define NH_TIMER1_VALUE    (*(volatile uint32_t *)0x40001004u)
#define NH_TIMER1_RELOAD   (*(volatile uint32_t *)0x40001008u)
#define NH_TIMER1_INTCLEAR (*(volatile uint32_t *)0x4000100Cu)
#define NH_NVIC_ISER0      (*(volatile uint32_t *)0xE000E100u)
#ifndef NH_BOARD_PROFILE_TICKS
#define NH_BOARD_PROFILE_TICKS 250u                  /* 10000 instructions */
#endif
#define NH_BOARD_PROFILE_MAX 65536u
static uint32_t nh_board_pc_[NH_BOARD_PROFILE_MAX];
static uint32_t nh_board_samples_;
void nh_board_irq_timer1(void) __attribute__((naked));
void nh_board_sample(const uint32_t *frame);

/* the exception frame the core pushed: r0-r3, r12, lr, pc, xpsr */
void nh_board_irq_timer1(void)
{
    __asm volatile ("mov r0, sp\n\tb nh_board_sample");
}

void nh_board_sample(const uint32_t *frame)
{
    NH_TIMER1_INTCLEAR = 1u;
    if (nh_board_samples_ < NH_BOARD_PROFILE_MAX) nh_board_pc_[nh_board_samples_++] = frame[6];
}

static int nh_board_cmp_(const void *a, const void *b)
{
    uint32_t x = *(const uint32_t *)a, y = *(const uint32_t *)b;
    return x < y ? -1 : x > y;
}

static void nh_board_profile_report(void)
{
    uint32_t i, j, n = nh_board_samples_;
    NH_TIMER1_CTRL = 0;
    qsort(nh_board_pc_, n, sizeof nh_board_pc_[0], nh_board_cmp_);
    for (i = 0; i < n; i = j) {
        for (j = i; j < n && nh_board_pc_[j] == nh_board_pc_[i]; ++j) {}
        fprintf(stderr, "# pc %08lx %lu\n", (unsigned long)nh_board_pc_[i], (unsigned long)(j - i));
    }
    fprintf(stderr, "# profile: %lu samples every %lu instructions\n", (unsigned long)n,
            (unsigned long)(NH_BOARD_PROFILE_TICKS * NH_BOARD_INSTRUCTIONS_PER_TICK));
}

static void nh_board_profile_start(void)
{
    NH_TIMER1_CTRL = 0;
    NH_TIMER1_RELOAD = NH_BOARD_PROFILE_TICKS;
    NH_TIMER1_VALUE = NH_BOARD_PROFILE_TICKS;
    NH_TIMER1_CTRL = 1u | 8u;                        /* enable, interrupt enable */
    NH_NVIC_ISER0 = 1u << 9;
    atexit(nh_board_profile_report);
}
#endif

/* semihosting SYS_GET_CMDLINE (0x15): qemu's -semihosting-config arg=...,arg=... joined by
 * spaces, the first the program's name */
static int nh_board_cmdline(char *buf, int size)
{
    struct { char *buf; int size; } block;
    register uint32_t r0 __asm("r0") = 0x15u;
    register void *r1 __asm("r1") = &block;
    block.buf = buf;
    block.size = size;
    __asm volatile ("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0 == 0 ? block.size : -1;
}

#define NH_MAX_ARGS 16

void nh_board_start(void)
{
    static char line[512];
    static char *argv[NH_MAX_ARGS + 1];
    char *p;
    int argc = 0, n;
    NH_TIMER0_CTRL = 0;
    NH_TIMER0_RELOAD = 0xFFFFFFFFu;
    NH_TIMER0_VALUE = 0xFFFFFFFFu;
    NH_TIMER0_CTRL = 1u;
    nh_board_last_ = NH_TIMER0_VALUE;
    initialise_monitor_handles();
    nh_board_calibration_ = nh_board_calibrate();
    atexit(nh_board_report);
    n = nh_board_cmdline(line, (int)sizeof line - 1);
    if (n < 0) n = 0;
    line[n] = '\0';
    for (p = strtok(line, " "); p != NULL && argc < NH_MAX_ARGS; p = strtok(NULL, " "))
        argv[argc++] = p;
    argv[argc] = NULL;
#ifdef NH_BOARD_PROFILE
    nh_board_profile_start();
#endif
    exit(main(argc, argv));
}
