/* mps2_an500.ld -- board file of nhmpc-codegen (not generated code): the memory of the Arm
 * MPS2 AN500 FPGA image (Cortex-M7), as qemu-system-arm -M mps2-an500 models it:
 *   0x00000000  4 MiB ZBT SSRAM1   here the "flash": vector table, code, constants, the
 *                                  initial values of .data (qemu's ELF loader writes them)
 *   0x20000000  4 MiB ZBT SSRAM2/3 here the RAM: .data, .bss, newlib's heap, the
 *                                  controller's block (nh_board_work), the stack on top
 * The reset handler (startup.c) copies .data from flash and zeroes .bss, as on a board whose
 * code really is in flash.  Sizes: flash = text + data, static RAM = data + bss + stack
 * (NH_STACK_BYTES) + the block <name>_work_size() (placed below the stack at run time) + the
 * heap newlib's stdio takes; the firmware reports each at exit (board.c). */
ENTRY(nh_board_reset)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

/* the stack reserved at the top of RAM; the firmware reports how much of it was used */
NH_STACK_BYTES = DEFINED(NH_STACK_BYTES) ? NH_STACK_BYTES : 32K;

SECTIONS
{
    .text :
    {
        KEEP(*(.nh_vectors))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

    .data : ALIGN(8)
    {
        __nh_data_start = .;
        *(.data .data.*)
        . = ALIGN(8);
        __nh_data_end = .;
    } > RAM AT > FLASH
    __nh_data_load = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(8)
    {
        __nh_bss_start = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(8);
        __nh_bss_end = .;
    } > RAM

    /* newlib's _sbrk grows its heap from `end` towards the controller's block */
    end = .;
    __end__ = .;

    __nh_stack_top = ORIGIN(RAM) + LENGTH(RAM);
    __nh_stack_limit = __nh_stack_top - NH_STACK_BYTES;
    ASSERT(__nh_stack_limit >= end, "mps2_an500.ld: .data + .bss + stack do not fit in RAM")
}
