# fast remap kernel
