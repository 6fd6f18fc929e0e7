<scene version="2.1.0">

<!-- Materials -->

    <!-- Metal type of material-->
    <bsdf type="itu-radio-material" id="reflector-mat">
        <string name="type" value="metal"/>
        <float name="thickness" value="0.01"/>
    </bsdf>


<!-- Shapes -->

	<shape type="ply" id="mesh-reflector">
		<string name="filename" value="meshes/reflector.ply"/>
		<boolean name="face_normals" value="true"/>
		<ref id="reflector-mat" name="bsdf"/>
	</shape>
</scene>
