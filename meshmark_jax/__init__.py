"""meshmark-jax: blind robust watermarking of 3D meshes (Zafeiriou, Tefas, Pitas, ICIP 2005)."""
