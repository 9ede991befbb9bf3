/* QEMU's mps2-an386 (Cortex-M4) and mps2-an500 (Cortex-M7) memory map: 4 MB of code memory at 0
 * (QEMU loads the ELF there), 4 MB of data RAM at 0x20000000. The frame buffer (.qpt_io) and the
 * heap share the RAM above .bss; the stack is the top QPT_STACK bytes: 32 KB, 25 times the largest
 * solve's peak (QOCO, 1.2 KB), small because the firmware scans it for the peak after every QP (a
 * solve that reaches its end stops the firmware with status 71). */
MEMORY
{
  CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
QPT_STACK = 32K;
INCLUDE qpt_sections.ld
