#include "outputs.h"

#include <Arduino.h>
#include <Wire.h>

#include "config.h"

namespace {

const int32_t kCalOffset[SOFTBOT_N_CHANNELS] = SOFTBOT_CAL_OFFSET;
const int32_t kCalGain[SOFTBOT_N_CHANNELS] = SOFTBOT_CAL_GAIN;

// MCP4728 Fast Write: per channel A..D two bytes 0b00 PD1 PD0 D11..D8, D7..D0 (PD = 00: on).
// Reference and gain are kept from the Sequential Write done in outputs_begin().
void mcp4728_fast_write(const uint16_t code[4]) {
  Wire.beginTransmission(SOFTBOT_MCP4728_ADDRESS);
  for (int i = 0; i < 4; ++i) {
    Wire.write(static_cast<uint8_t>((code[i] >> 8) & 0x0F));
    Wire.write(static_cast<uint8_t>(code[i] & 0xFF));
  }
  Wire.endTransmission();
}

// MCP4728 Sequential Write from channel A (0b01010 00 UDAC=0): DAC registers and EEPROM, each
// channel VREF=1 (internal 2.048 V), PD=00, gain x1, code 0, so a power-cycled chip starts at 0 V.
void mcp4728_zero_with_eeprom() {
  Wire.beginTransmission(SOFTBOT_MCP4728_ADDRESS);
  Wire.write(static_cast<uint8_t>(0x50));
  for (int i = 0; i < 4; ++i) {
    Wire.write(static_cast<uint8_t>(0x80));
    Wire.write(static_cast<uint8_t>(0x00));
  }
  Wire.endTransmission();
}

}  // namespace

uint16_t outputs_code(uint8_t channel, uint16_t counts) {
  if (counts == 0 || channel >= SOFTBOT_N_CHANNELS) return 0;  // vent is exactly 0 V
  int32_t code = kCalOffset[channel] + (static_cast<int32_t>(counts) * kCalGain[channel]) / 4096;
  if (code < 0) code = 0;
  if (code > 4095) code = 4095;
  return static_cast<uint16_t>(code);
}

void outputs_begin() {
  analogWriteResolution(12);
  analogWrite(DAC0, 0);
  analogWrite(DAC1, 0);
  Wire.begin();
  Wire.setClock(SOFTBOT_I2C_CLOCK_HZ);
  mcp4728_zero_with_eeprom();
  delay(60);  // EEPROM write cycle (max 50 ms) before the first Fast Write
}

void outputs_write(const uint16_t* counts, uint8_t n) {
  uint16_t code[SOFTBOT_N_CHANNELS] = {0};
  for (uint8_t i = 0; i < n && i < SOFTBOT_N_CHANNELS; ++i) code[i] = outputs_code(i, counts[i]);
  analogWrite(DAC0, code[0]);
  analogWrite(DAC1, code[1]);
  uint16_t ext[4] = {0, 0, 0, 0};
  for (int i = 0; i < 4 && 2 + i < SOFTBOT_N_CHANNELS; ++i) ext[i] = code[2 + i];
  mcp4728_fast_write(ext);
}
