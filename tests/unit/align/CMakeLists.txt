# tests of align
