"""The MuJoCo closed loop, fall detection, MCAP recording and replay, and the command line."""
