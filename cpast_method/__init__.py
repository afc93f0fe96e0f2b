"""cpast's methods: NeuS-W (the backbone) and the cpast losses, plugged into cpast_studio."""
