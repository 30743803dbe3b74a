# health integration tests
