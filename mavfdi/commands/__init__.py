"""One module per CLI command group; each only parses arguments and calls the library."""
