# tests of health
