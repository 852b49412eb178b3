"""`formation report`: metrics and the thesis' figures from a recorded bag."""
