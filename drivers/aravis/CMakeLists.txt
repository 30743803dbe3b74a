# aravis driver
