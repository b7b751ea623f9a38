# One analog pin of the controller. domain says what state measures.
uint8 CURRENT=0
uint8 VOLTAGE=1

uint8 pin
uint8 domain # CURRENT or VOLTAGE
float32 state
