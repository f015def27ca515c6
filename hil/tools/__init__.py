"""Device and data tools: conformance checks, device listing and scans, the demo, shape training,
orientation, recordings and the benchmark runner."""
