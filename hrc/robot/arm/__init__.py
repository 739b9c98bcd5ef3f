"""Robot arm backends behind one interface: a kinematic simulator and the xArm SDK."""
