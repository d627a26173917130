"""Support code for the tests and benchmarks (log builders, the fuzzer, a recording UDP hub); not part of mavfdi."""
