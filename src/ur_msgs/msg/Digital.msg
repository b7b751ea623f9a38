# One digital pin of the controller: its number and level.
uint8 pin
bool state
