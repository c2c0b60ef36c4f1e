"""Force-tracking control laws of Ding et al. (PI+DOB, MBITSMFC eq. 49, MFITSMFC eq. 50, AITSMFC
eq. 47/34 with the robust exact differentiator eq. 45) as pure cores, and the force_controller
node."""
