// The depth pre-pass of the forward renderer: depth only, so that the forward pass shades
// each covered sample once (the nearest surface), not every fragment drawn over it.
void main() {}
