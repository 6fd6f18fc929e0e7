<scene version="2.1.0">

<!-- Materials -->

    <bsdf type="itu-radio-material" id="box-mat">
        <string name="type" value="metal"/>
        <float name="thickness" value="1."/>
    </bsdf>

<!-- Shapes -->

	<shape type="ply" id="mesh-box">
		<string name="filename" value="meshes/box.ply"/>
		<boolean name="face_normals" value="true"/>
		<ref id="box-mat" name="bsdf"/>
	</shape>
</scene>
