# replay integration tests
