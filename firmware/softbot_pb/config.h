// softbot pressure board: compile-time configuration (Arduino Due, SOFTBOT-PB/1 protocol).
#ifndef SOFTBOT_PB_CONFIG_H
#define SOFTBOT_PB_CONFIG_H

#define SOFTBOT_FW_VERSION "1.0.0"

// Regulators wired: channel 0 -> DAC0, 1 -> DAC1, 2..5 -> MCP4728 A..D (see docs/hardware.md).
#define SOFTBOT_N_CHANNELS 6

// Hard clamp in 0.1 kPa. The regulators (Camozzi K8P, 0-4 bar) reach 400 kPa at 10 V; the host
// lowers the clamp further at run start with the L command (rig file board.max_kpa).
#define SOFTBOT_HARD_MAX_TENTHS 4000

#define SOFTBOT_DEFAULT_WATCHDOG_MS 500

// Native USB port (the paper's "native USB port"); the baud rate is ignored by USB CDC.
#define SOFTBOT_SERIAL SerialUSB
#define SOFTBOT_BAUD 115200

// External DAC for channels 2..5: MCP4728 on Wire (SDA pin 20, SCL pin 21), address 0x60.
#define SOFTBOT_MCP4728_ADDRESS 0x60
#define SOFTBOT_I2C_CLOCK_HZ 400000

// SAM3X hardware watchdog: resets the Due if loop() stalls (the outputs then fall to 0 V).
#define SOFTBOT_HW_WATCHDOG_MS 250

// Per-channel calibration of the analog chain: DAC code = offset + counts * gain / 4096,
// measured with a multimeter at the regulator input (ideal: offset 0, gain 4096).
#define SOFTBOT_CAL_OFFSET {0, 0, 0, 0, 0, 0}
#define SOFTBOT_CAL_GAIN {4096, 4096, 4096, 4096, 4096, 4096}

#endif
