"""The controller as Cortex-M7 firmware under qemu (README.md)."""
