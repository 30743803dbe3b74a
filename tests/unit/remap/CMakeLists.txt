# tests of remap
