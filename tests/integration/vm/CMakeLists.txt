# vm integration tests
