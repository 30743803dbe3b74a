# health socket, sd_notify
