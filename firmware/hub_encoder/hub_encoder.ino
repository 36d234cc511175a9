// hilgait hub encoder, line protocol v1 (see docs/odometry.md).
// Board: Arduino Uno / Nano (ATmega328P, 16 MHz). Quadrature encoder A on D2 (INT0), B on D3 (INT1),
// 5 V and GND; open-collector encoders need the internal pull-ups enabled below.
// Every 4 ms: "$TTTTTTTT,CCCCCCCC*KK\n" = micros() and the x4 count as 8 upper-case hex digits each,
// KK = CRC-8 (poly 0x07, init 0) of the 17 characters between '$' and '*'. 115200 baud.

const uint8_t PIN_A = 2, PIN_B = 3;
const unsigned long PERIOD_US = 4000;  // 250 Hz

volatile int32_t count = 0;
volatile uint8_t last_ab = 0;

// Quadrature decoding: index = previous AB << 2 | current AB; +1 / -1 / 0 (invalid transitions ignored).
const int8_t QDEC[16] = {0, +1, -1, 0, -1, 0, 0, +1, +1, 0, 0, -1, 0, -1, +1, 0};

void on_edge() {
  uint8_t ab = (digitalRead(PIN_A) << 1) | digitalRead(PIN_B);
  count += QDEC[(last_ab << 2) | ab];
  last_ab = ab;
}

uint8_t crc8(const char *s, uint8_t n) {
  uint8_t crc = 0;
  for (uint8_t i = 0; i < n; i++) {
    crc ^= (uint8_t)s[i];
    for (uint8_t b = 0; b < 8; b++) crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ 0x07) : (uint8_t)(crc << 1);
  }
  return crc;
}

void hex8(char *out, uint32_t v) {
  for (int8_t i = 7; i >= 0; i--) { uint8_t d = v & 0xF; out[i] = d < 10 ? '0' + d : 'A' + d - 10; v >>= 4; }
}

void setup() {
  pinMode(PIN_A, INPUT_PULLUP);
  pinMode(PIN_B, INPUT_PULLUP);
  last_ab = (digitalRead(PIN_A) << 1) | digitalRead(PIN_B);
  attachInterrupt(digitalPinToInterrupt(PIN_A), on_edge, CHANGE);
  attachInterrupt(digitalPinToInterrupt(PIN_B), on_edge, CHANGE);
  Serial.begin(115200);
}

void loop() {
  static unsigned long next = micros();
  if ((long)(micros() - next) < 0) return;
  next += PERIOD_US;
  noInterrupts();
  int32_t c = count;
  unsigned long t = micros();
  interrupts();
  char line[23];
  line[0] = '$';
  hex8(line + 1, (uint32_t)t);
  line[9] = ',';
  hex8(line + 10, (uint32_t)c);
  uint8_t k = crc8(line + 1, 17);
  line[18] = '*';
  line[19] = "0123456789ABCDEF"[k >> 4];
  line[20] = "0123456789ABCDEF"[k & 0xF];
  line[21] = '\n';
  Serial.write(line, 22);
}
