# systemd unit, sysusers and tmpfiles entries (see issue: service).
