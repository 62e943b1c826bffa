// Analog outputs to the proportional regulators' 0-10 V set-point inputs (Arduino Due).
//   channel 0 -> DAC0, channel 1 -> DAC1 (0.55-2.75 V, shifted and amplified to 0-10 V);
//   channels 2..5 -> MCP4728 A..D on I2C (0-2.048 V internal reference, amplified to 0-10 V).
#ifndef SOFTBOT_PB_OUTPUTS_H
#define SOFTBOT_PB_OUTPUTS_H

#include <stdint.h>

void outputs_begin();                                   // zero every output (and the MCP4728 EEPROM)
void outputs_write(const uint16_t* counts, uint8_t n);  // ideal counts 0..4095 = 0..400 kPa
uint16_t outputs_code(uint8_t channel, uint16_t counts);  // after per-channel calibration

#endif
