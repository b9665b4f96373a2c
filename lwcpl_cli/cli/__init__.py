"""The command-line layer: parse, call one library function, print."""
