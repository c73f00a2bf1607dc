"""The camera stage: synthetic near-infrared frames and the seam scenarios."""
