// magtwin firmware for the Infineon TLE493D-P2B6 MS2GO ("2GO") kit, Arduino IDE with XMC for Arduino and the
// "XENSIV 3D Magnetic Sensor TLx493D" library. Prints one CSV line per sample at 115200 baud:
//     t_ms,bx,by,bz,T      (milliseconds since start, mT with 4 decimals, deg C)
// which bridge/hall.py (SerialHall) reads. Four decimals keep the resolution of averaged samples
// (Serial.print(double) alone prints two).
#include "TLx493D_inc.hpp"

using namespace ifx::tlx493d;

TLx493D_P2B6 dut(Wire, TLx493D_IIC_ADDR_A0_e);

void setup() {
  Serial.begin(115200);
  dut.setPowerPin(15, OUTPUT, INPUT, HIGH, LOW, 0, 250000);  // the 2GO kit powers the sensor from pin 15
  dut.begin();
  // Full range (+-160 mT linear, 0.13 mT/LSB); use TLx493D_SHORT_RANGE_e for 0.065 mT/LSB below +-100 mT.
  dut.setSensitivity(TLx493D_FULL_RANGE_e);
}

void loop() {
  double t, x, y, z;
  if (dut.getMagneticFieldAndTemperature(&x, &y, &z, &t)) {
    Serial.print(millis()); Serial.print(',');
    Serial.print(x, 4); Serial.print(',');
    Serial.print(y, 4); Serial.print(',');
    Serial.print(z, 4); Serial.print(',');
    Serial.println(t, 2);
  }
  delay(5);
}
