# alignctl
