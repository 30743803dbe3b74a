# tests of pipeline
