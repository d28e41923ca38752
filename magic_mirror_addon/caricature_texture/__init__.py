"""The caricature texture of an enrolled head (paper, "Caricature Texture Map"): each view
stylized (``stylize``, ``learned``), the views fused by graph cut (``graphcut``, ``fuse``), what no
view saw filled and Poisson-integrated (``texture.fill``); ``pipeline`` runs it on an enrollment.

It sits above ``enroll`` (it reads an enrollment folder); the photo texture it builds on
(``texture``) sits below."""
