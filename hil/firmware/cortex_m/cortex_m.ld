/* The replay image on QEMU's MPS2 boards (AN500: Cortex-M7, AN386: Cortex-M4): code and
 * constant data in ZBT SSRAM1 at 0 (the boot alias; 4 MB), data, bss and the stack in
 * SSRAM2/3 at 0x20000000 (4 MB). The harness (start-up, replay driver) is linked first, then
 * everything the controller executes (its unit, libc/libgcc helpers) between __measured_start and
 * __measured_end: the range the instruction profile is taken over. */
MEMORY {
    CODE (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
ENTRY(reset_handler)
SECTIONS {
    .text : {
        KEEP(*(.vectors))
        *startup.o(.text .text.*)
        *replay.o(.text .text.*)
        *(.text.harness)
        . = ALIGN(4);
        __measured_start = .;
        *(.text .text.*)
        . = ALIGN(4);
        __measured_end = .;
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > CODE
    .ARM.exidx : { *(.ARM.exidx*) } > CODE
    __data_load = LOADADDR(.data);
    .data : { __data_start = .; *(.data .data.*) . = ALIGN(4); __data_end = .; } > RAM AT > CODE
    .bss (NOLOAD) : { __bss_start = .; *(.bss .bss.* COMMON) . = ALIGN(4); __bss_end = .; } > RAM
    __stack_top = ORIGIN(RAM) + LENGTH(RAM);
}
