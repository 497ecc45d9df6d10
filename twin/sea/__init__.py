"""The sea: the ship model of section II, its waves, and the motion profiles (the 10 ms table) the rig tracks."""
