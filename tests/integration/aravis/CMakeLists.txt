# aravis integration tests
