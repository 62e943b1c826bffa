// softbot pressure board firmware (Arduino Due): SOFTBOT-PB/1 over the native USB port.
// Protocol, clamp and watchdog live in protocol.cpp (portable, host-tested); this file is the glue:
// read bytes from SerialUSB, answer, drive the outputs, feed the SAM3X hardware watchdog.
#include <Arduino.h>

#include "config.h"
#include "outputs.h"
#include "protocol.h"

static softbot::PressureBoard board(SOFTBOT_N_CHANNELS, SOFTBOT_HARD_MAX_TENTHS, SOFTBOT_FW_VERSION);
static uint32_t written_generation = 0xFFFFFFFFu;

// Called by the Due core before setup(): the SAM3X watchdog mode register can be written once.
void watchdogSetup(void) { watchdogEnable(SOFTBOT_HW_WATCHDOG_MS); }

static void update_outputs() {
  if (board.generation() != written_generation) {
    outputs_write(board.counts(), board.channels());
    written_generation = board.generation();
  }
}

void setup() {
  outputs_begin();  // first thing: every regulator to 0 V
  update_outputs();
  SOFTBOT_SERIAL.begin(SOFTBOT_BAUD);
}

void loop() {
  watchdogReset();
  int budget = 256;  // bytes per pass, so the watchdog tick below is never starved
  while (budget-- > 0 && SOFTBOT_SERIAL.available() > 0) {
    int c = SOFTBOT_SERIAL.read();
    if (c < 0) break;
    if (board.feed(static_cast<char>(c), millis())) {
      update_outputs();  // outputs change before the reply reports them
      SOFTBOT_SERIAL.write(reinterpret_cast<const uint8_t*>(board.reply()), board.replyLength());
    }
  }
  board.tick(millis());
  update_outputs();
}
